/** The report's figures as a table: strides per leg, RMS errors, peaks against the actuator limits. */
import { fixed, h } from "../../dom";
import { DEG_PER_RAD } from "../../charts/band";
import { noun } from "../../live/plural";
import { capitalised, JOINTS, LEGS, PULLEYS, type ReportJson } from "./report_types";

export interface SummaryRow {
  part: string;
  rmsErrorDeg: number | null;
  rmsComplianceDeg: number | null;
  peakTorqueNm: number;
  peakMeanTorqueNm: number | null;
  torquePct: number;
  /** Joints: the share of the joint's torque maximum; pulleys: of τ_lim. */
  torqueOf: string;
  peakSpeedRadS: number;
  speedPct: number | null;
  withinLimits: boolean;
}

/** One row per joint and per pulley, right leg first. */
export function summaryRows(report: ReportJson): SummaryRow[] {
  const rows: SummaryRow[] = [];
  for (const leg of LEGS) {
    for (const joint of JOINTS) {
      const j = report.joints[`${leg}_${joint}`];
      if (!j) continue;
      rows.push({
        part: `${capitalised(leg)} ${joint}`,
        rmsErrorDeg: j.rms_error_rad * DEG_PER_RAD,
        rmsComplianceDeg: j.rms_compliance_error_rad * DEG_PER_RAD,
        peakTorqueNm: j.peak_torque_nm,
        peakMeanTorqueNm: j.torque_speed.peak_mean_torque_nm,
        torquePct: j.peak_torque_fraction_of_max * 100,
        torqueOf: `of ${fixed(j.torque_max_nm, 1)} N·m max`,
        peakSpeedRadS: j.peak_speed_rad_s,
        speedPct: null,
        withinLimits: j.peak_torque_fraction_of_max <= 1,
      });
    }
    for (const pulley of PULLEYS) {
      const p = report.pulleys[`${leg}_${pulley}`];
      if (!p) continue;
      rows.push({
        part: `${capitalised(leg)} pulley ${pulley.toUpperCase()}`,
        rmsErrorDeg: null,
        rmsComplianceDeg: null,
        peakTorqueNm: p.peak_torque_nm,
        peakMeanTorqueNm: p.peak_mean_torque_nm,
        torquePct: p.peak_torque_fraction_of_limit * 100,
        torqueOf: `of τ_lim ${fixed(report.limits.pulley_torque_limit_nm, 2)} N·m`,
        peakSpeedRadS: p.peak_speed_rad_s,
        speedPct: p.peak_speed_fraction_of_limit * 100,
        withinLimits: p.within_limits,
      });
    }
  }
  return rows;
}

export function summarySection(report: ReportJson): HTMLElement {
  const strides = (leg: "right" | "left") =>
    h("span", { class: "stride-count" }, `${capitalised(leg)} leg: `, h("strong", { "data-testid": `report-strides-${leg}` }, String(report.strides[leg] ?? 0)), ` ${noun(report.strides[leg] ?? 0, "stride")}`);
  const head = ["Part", "RMS total error (°)", "RMS compliance error (°)", "Peak torque (N·m)", "Peak mean torque (N·m)", "Peak torque vs limit", "Peak speed (rad/s)", "Peak speed vs q̇_lim", "Within limits"];
  const body = summaryRows(report).map((row) =>
    h(
      "tr",
      {},
      h("td", {}, row.part),
      h("td", { class: "num" }, fixed(row.rmsErrorDeg, 2)),
      h("td", { class: "num" }, fixed(row.rmsComplianceDeg, 2)),
      h("td", { class: "num" }, fixed(row.peakTorqueNm, 2)),
      h("td", { class: "num" }, fixed(row.peakMeanTorqueNm, 2)),
      h("td", { class: "num" }, `${fixed(row.torquePct, 1)} % `, h("span", { class: "muted" }, row.torqueOf)),
      h("td", { class: "num" }, fixed(row.peakSpeedRadS, 2)),
      h("td", { class: "num" }, row.speedPct === null ? "—" : `${fixed(row.speedPct, 1)} %`),
      h("td", {}, h("span", { class: `pill ${row.withinLimits ? "ok" : "bad"}` }, row.withinLimits ? "yes" : "no")),
    ),
  );
  return h(
    "section",
    { class: "card report-summary", "data-testid": "report-summary" },
    h("h2", {}, "Summary"),
    h("p", { class: "strides" }, strides("right"), strides("left"), h("span", { class: "muted" }, "complete strides, heel strike to heel strike, averaged below")),
    h("table", { class: "list" }, h("thead", {}, h("tr", {}, head.map((title) => h("th", {}, title)))), h("tbody", {}, body)),
  );
}
