/**
 * Paper Fig. 10 for both legs: the mean torque–speed loop of (a) each driving pulley, normalised by its
 * actuator's limits with the box ‖ν‖∞ ≤ 1 it can deliver, and (b) each joint in N·m and rad/s; the shaded
 * ellipses are the 1-sd spread over strides every 5 % of the gait phase.
 */
import { h } from "../../dom";
import type { ChartSet } from "../../charts/chart_set";
import type { Polygon } from "../../charts/ellipse";
import { LIMIT_BOX, normaliseTrajectory, symmetricExtent, trajectoryEllipses, type Trajectory } from "../../charts/torque_speed";
import { xyChart, type XyLine } from "../../charts/xy";
import { capitalised, LEGS, type Leg, type ReportJson } from "./report_types";

export const ELLIPSE_STEP_PCT = 5;
const FIRST_COLOUR = "#1f6feb";
const SECOND_COLOUR = "#e16f24";
const BOX_COLOUR = "#cf222e";
const CHART_HEIGHT_PX = 300;

interface Panel {
  title: string;
  lines: XyLine[];
}

function trajectoryLine(label: string, colour: string, trajectory: Trajectory): XyLine {
  return { label, colour, line: { x: trajectory.speed, y: trajectory.torque }, shades: trajectoryEllipses(trajectory, ELLIPSE_STEP_PCT) };
}

function pulleyPanel(report: ReportJson, leg: Leg): Panel {
  const { pulley_speed_limit_rad_s: speed, pulley_torque_limit_nm: torque } = report.limits;
  const lines: XyLine[] = [];
  (["a", "b"] as const).forEach((name, i) => {
    const pulley = report.pulleys[`${leg}_${name}`];
    if (pulley) lines.push(trajectoryLine(`Pulley ${name.toUpperCase()}`, i ? SECOND_COLOUR : FIRST_COLOUR, normaliseTrajectory(pulley.torque_speed, speed, torque)));
  });
  lines.push({ label: "‖ν‖∞ ≤ 1", colour: BOX_COLOUR, line: LIMIT_BOX, dash: [6, 4], width: 1.5 });
  return { title: `${capitalised(leg)} leg pulleys (normalised)`, lines };
}

function jointPanel(report: ReportJson, leg: Leg): Panel {
  const lines: XyLine[] = [];
  (["hip", "knee"] as const).forEach((name, i) => {
    const joint = report.joints[`${leg}_${name}`];
    if (joint) lines.push(trajectoryLine(capitalised(name), i ? SECOND_COLOUR : FIRST_COLOUR, normaliseTrajectory(joint.torque_speed)));
  });
  return { title: `${capitalised(leg)} leg joints`, lines };
}

const outlines = (panels: Panel[]): Polygon[] => panels.flatMap((p) => p.lines.flatMap((l) => [l.line, ...(l.shades ?? [])]));

function legend(items: [string, string, boolean][]): HTMLElement {
  return h(
    "div",
    { class: "legend" },
    items.map(([label, colour, dashed]) => h("span", { class: "legend-item" }, h("span", { class: `swatch${dashed ? " dashed" : ""}`, style: `border-color: ${colour}` }), label)),
    h("span", { class: "muted" }, `line: mean loop · ellipses: ± 1 sd every ${ELLIPSE_STEP_PCT} % of the phase`),
  );
}

export function fig10Section(report: ReportJson, charts: ChartSet): { section: HTMLElement; draw: () => void } {
  const pulleys = LEGS.map((leg) => pulleyPanel(report, leg));
  const joints = LEGS.map((leg) => jointPanel(report, leg));
  // One range per kind, so the two legs compare at a glance.
  const pulleyRange = { x: symmetricExtent(outlines(pulleys), "x", 1.2), y: symmetricExtent(outlines(pulleys), "y", 1.2) };
  const jointRange = { x: symmetricExtent(outlines(joints), "x", 1), y: symmetricExtent(outlines(joints), "y", 10) };
  const cells: [HTMLElement, Panel, { x: string; y: string }, { x: number; y: number }][] = [];
  const cell = (panel: Panel, axes: { x: string; y: string }, range: { x: number; y: number }) => {
    const element = h("div", { class: "chart square" });
    cells.push([element, panel, axes, range]);
    return h("div", {}, h("h4", {}, panel.title), element);
  };
  const pulleyAxes = { x: "Speed q̇ / q̇_lim", y: "Torque τ / τ_lim" };
  const jointAxes = { x: "Speed (rad/s)", y: "Torque (N·m)" };
  const { pulley_speed_limit_rad_s: qdot, pulley_torque_limit_nm: tau } = report.limits;
  const section = h(
    "section",
    { class: "card report-figure", "data-testid": "report-fig10" },
    h("h2", {}, "Torque–speed of pulleys and joints (paper Fig. 10)"),
    h("h3", {}, `(a) Driving pulleys, normalised by q̇_lim = ${qdot} rad/s and τ_lim = ${tau} N·m`),
    legend([
      ["Pulley A", FIRST_COLOUR, false],
      ["Pulley B", SECOND_COLOUR, false],
      ["Actuator limits ‖ν‖∞ ≤ 1", BOX_COLOUR, true],
    ]),
    h("div", { class: "chart-grid two" }, pulleys.map((panel) => cell(panel, pulleyAxes, pulleyRange))),
    h("h3", {}, "(b) Joints"),
    legend([
      ["Hip", FIRST_COLOUR, false],
      ["Knee", SECOND_COLOUR, false],
    ]),
    h("div", { class: "chart-grid two" }, joints.map((panel) => cell(panel, jointAxes, jointRange))),
  );
  const draw = () => {
    for (const [element, panel, axes, range] of cells) {
      const chart = xyChart(panel.lines, axes, range.x, range.y);
      charts.add(element, chart.options, chart.data, CHART_HEIGHT_PX);
    }
  };
  return { section, draw };
}
