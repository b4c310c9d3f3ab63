/**
 * The session's settings timeline: every accepted request (the first is the initial settings), what the
 * device reported applied and when, as a step chart and a table.
 */
import uPlot from "uplot";
import type { SettingChange } from "../../api/client";
import { h } from "../../dom";
import type { ChartSet } from "../../charts/chart_set";
import { localTime } from "../../ui/format";
import { LEG_COLOUR } from "./report_types";
import { settingsText, timelineSeries } from "./timeline_series";

const STATE_TEXT: Record<string, string> = { APPLIED: "applied", PENDING: "waiting for the device", SUPERSEDED: "overtaken by a later request" };

function chartOptions(): Omit<uPlot.Options, "width" | "height"> {
  const step = uPlot.paths.stepped!({ align: 1 });
  const line = (label: string, stroke: string, scale: string, dash?: number[]): uPlot.Series => ({ label, stroke, scale, dash, width: 2, paths: step, points: { show: false } });
  return {
    series: [
      {},
      line("Left requested (%)", LEG_COLOUR.left, "pct", [5, 4]),
      line("Right requested (%)", LEG_COLOUR.right, "pct", [5, 4]),
      line("Speed requested (km/h)", "#5b6675", "kmh", [5, 4]),
      line("Left applied (%)", LEG_COLOUR.left, "pct"),
      line("Right applied (%)", LEG_COLOUR.right, "pct"),
      line("Speed applied (km/h)", "#5b6675", "kmh"),
    ],
    scales: { pct: { range: [0, 100] }, kmh: { range: (_u, _min, max) => [0, Math.max(1, Math.ceil((max ?? 1) + 0.5))] } },
    axes: [{}, { scale: "pct", label: "Assistance (%)", labelSize: 18, size: 48 }, { scale: "kmh", side: 1, label: "Gait speed (km/h)", labelSize: 18, size: 48, grid: { show: false } }],
    legend: { live: false },
    cursor: { drag: { x: false, y: false } },
  };
}

export function timelineSection(changes: SettingChange[], endS: number, charts: ChartSet): { section: HTMLElement; draw: () => void } {
  const chartBox = h("div", { class: "chart" });
  const rows = changes.map((change, i) =>
    h(
      "tr",
      { dataset: { state: change.state } },
      h("td", {}, localTime(change.requested_at)),
      h("td", {}, i === 0 ? "initial settings" : settingsText(change.old)),
      h("td", {}, settingsText(change.requested)),
      h("td", {}, h("span", { class: `pill ${change.state === "APPLIED" ? "ok" : change.state === "PENDING" ? "warn" : ""}` }, STATE_TEXT[change.state] ?? change.state)),
      h("td", {}, settingsText(change.applied)),
      h("td", {}, localTime(change.applied_at)),
    ),
  );
  const table = h(
    "table",
    { class: "list" },
    h("thead", {}, h("tr", {}, ["Requested at", "From", "Requested", "State", "Applied (device read-back)", "Applied at"].map((t) => h("th", {}, t)))),
    h("tbody", {}, rows.length ? rows : h("tr", {}, h("td", { colspan: 6, class: "muted" }, "No settings recorded."))),
  );
  const section = h("section", { class: "card", "data-testid": "settings-timeline" }, h("h2", {}, "Settings timeline"), h("p", { class: "muted" }, "Dashed: requested by the therapist; solid: applied, as the device reported back."), chartBox, table);
  const draw = () => {
    const series = timelineSeries(changes, endS);
    if (series.t.length < 2) return;
    const data = [series.t, series.requestedLeftPct, series.requestedRightPct, series.requestedSpeedKmH, series.appliedLeftPct, series.appliedRightPct, series.appliedSpeedKmH] as uPlot.AlignedData;
    charts.add(chartBox, chartOptions(), data, 200);
  };
  return { section, draw };
}
