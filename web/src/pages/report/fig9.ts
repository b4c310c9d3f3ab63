/**
 * Paper Fig. 9 for both legs: (a) desired and actual joint angle, (b) total error and the error due to
 * belt compliance, (c) joint torque; each the mean over strides with a ±1 sd band, over the gait phase
 * from heel strike (0 %) to the next (100 %). Flexion positive.
 */
import uPlot from "uplot";
import { h } from "../../dom";
import { bandChart, DEG_PER_RAD, type BandLine } from "../../charts/band";
import type { ChartSet } from "../../charts/chart_set";
import { capitalised, JOINTS, LEG_COLOUR, LEGS, type JointJson, type ReportJson } from "./report_types";

const DESIRED_COLOUR = "#5b6675";
const TOTAL_ERROR_COLOUR = "#cf222e";
const COMPLIANCE_ERROR_COLOUR = "#9a6700";
const CHART_HEIGHT_PX = 190;

interface Row {
  title: string;
  unit: string;
  scale: number;
  lines: (joint: JointJson, colour: string) => BandLine[];
  legend: (colour: string) => [string, string, boolean][];
}

const ROWS: Row[] = [
  {
    title: "(a) Desired and actual joint angle",
    unit: "Angle (°)",
    scale: DEG_PER_RAD,
    lines: (j, colour) => [
      { label: "Desired", colour: DESIRED_COLOUR, profile: j.desired_rad, dash: [6, 4] },
      { label: "Actual", colour, profile: j.actual_rad },
    ],
    legend: (colour) => [
      ["Desired", DESIRED_COLOUR, true],
      ["Actual", colour, false],
    ],
  },
  {
    title: "(b) Total position error and error due to belt compliance",
    unit: "Error (°)",
    scale: DEG_PER_RAD,
    lines: (j) => [
      { label: "Total error", colour: TOTAL_ERROR_COLOUR, profile: j.total_error_rad },
      { label: "Compliance error", colour: COMPLIANCE_ERROR_COLOUR, profile: j.compliance_error_rad, dash: [6, 4] },
    ],
    legend: () => [
      ["Total error (actual − desired)", TOTAL_ERROR_COLOUR, false],
      ["Due to belt compliance", COMPLIANCE_ERROR_COLOUR, true],
    ],
  },
  {
    title: "(c) Joint torque",
    unit: "Torque (N·m)",
    scale: 1,
    lines: (j, colour) => [{ label: "Torque", colour, profile: j.torque_nm }],
    legend: () => LEGS.map((leg) => [`${capitalised(leg)} leg`, LEG_COLOUR[leg], false]),
  },
];

function legendItem([label, colour, dashed]: [string, string, boolean]): HTMLElement {
  return h("span", { class: "legend-item" }, h("span", { class: `swatch${dashed ? " dashed" : ""}`, style: `border-color: ${colour}` }), label);
}

function chartOptions(row: Row, title: string, chart: ReturnType<typeof bandChart>): Omit<uPlot.Options, "width" | "height"> {
  return {
    title,
    series: chart.series,
    bands: chart.bands,
    legend: { show: false },
    cursor: { drag: { x: false, y: false } },
    scales: { x: { time: false, range: [0, 100] } },
    axes: [
      { label: "Gait phase (%)", labelSize: 18, size: 30 },
      { label: row.unit, labelSize: 18, size: 44 },
    ],
  };
}

/** The figure's section; its charts are drawn once the section is in the document (`draw`). */
export function fig9Section(report: ReportJson, charts: ChartSet): { section: HTMLElement; draw: () => void } {
  const cells: [HTMLElement, Row, string, JointJson, string][] = [];
  const rows = ROWS.map((row) => {
    const grid = h("div", { class: "chart-grid four" });
    for (const leg of LEGS) {
      for (const joint of JOINTS) {
        const data = report.joints[`${leg}_${joint}`];
        const cell = h("div", { class: "chart", "data-chart": `${row.unit}-${leg}-${joint}` });
        grid.append(cell);
        if (data) cells.push([cell, row, `${capitalised(leg)} ${joint}`, data, LEG_COLOUR[leg]]);
      }
    }
    const legend = h("div", { class: "legend" }, row.legend(LEG_COLOUR.right).map(legendItem), h("span", { class: "muted" }, "line: mean · shade: ± 1 sd"));
    return h("div", { class: "figure-row" }, h("h3", {}, row.title), legend, grid);
  });
  const section = h(
    "section",
    { class: "card report-figure", "data-testid": "report-fig9" },
    h("h2", {}, "Gait patterns and torques (paper Fig. 9)"),
    h("p", { class: "muted" }, "Averaged over the strides of each leg, from heel strike; flexion positive."),
    rows,
  );
  const draw = () => {
    for (const [cell, row, title, joint, colour] of cells) {
      const chart = bandChart(report.phase, row.lines(joint, colour), row.scale);
      charts.add(cell, chartOptions(row, title, chart), chart.data, CHART_HEIGHT_PX);
    }
  };
  return { section, draw };
}
