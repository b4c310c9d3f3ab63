import { describe, expect, it } from "vitest";
import { summaryRows, summarySection } from "./summary";
import type { JointJson, PulleyJson, ReportJson } from "./report_types";

const flat = { mean: [0], sd: [0] };
const ts = (peakMeanTorque: number) => ({ speed_mean_rad_s: [0], torque_mean_nm: [0], covariance: [[[0, 0], [0, 0]]], peak_mean_torque_nm: peakMeanTorque, peak_mean_speed_rad_s: 0 });

function joint(rmsRad: number, peakNm: number, maxNm: number): JointJson {
  return {
    desired_rad: flat,
    actual_rad: flat,
    total_error_rad: flat,
    compliance_error_rad: flat,
    torque_nm: flat,
    torque_speed: ts(peakNm / 2),
    rms_error_rad: rmsRad,
    rms_compliance_error_rad: rmsRad / 2,
    peak_torque_nm: peakNm,
    peak_speed_rad_s: 3,
    torque_max_nm: maxNm,
    peak_torque_fraction_of_max: peakNm / maxNm,
  };
}

function pulley(torqueFraction: number, speedFraction: number): PulleyJson {
  return {
    torque_speed: ts(8.09),
    peak_mean_torque_nm: 8.09,
    peak_torque_nm: torqueFraction * 31.25,
    peak_speed_rad_s: speedFraction * 15,
    peak_torque_fraction_of_limit: torqueFraction,
    peak_speed_fraction_of_limit: speedFraction,
    within_limits: torqueFraction <= 1 && speedFraction <= 1,
  };
}

const report: ReportJson = {
  phase: [0],
  strides: { right: 12, left: 11 },
  limits: { pulley_torque_limit_nm: 31.25, pulley_speed_limit_rad_s: 15, hip_torque_max_nm: 62, knee_torque_max_nm: 78.125 },
  joints: { right_hip: joint(Math.PI / 180, 31, 62), right_knee: joint(0, 80, 78.125), left_hip: joint(0, 1, 62), left_knee: joint(0, 1, 78.125) },
  pulleys: { right_a: pulley(0.261, 0.5), right_b: pulley(0.2, 1.2), left_a: pulley(0.1, 0.1), left_b: pulley(0.1, 0.1) },
};

describe("summaryRows", () => {
  it("lists the right leg's hip, knee and pulleys A and B first, then the left leg's", () => {
    expect(summaryRows(report).map((r) => r.part)).toEqual([
      "Right hip",
      "Right knee",
      "Right pulley A",
      "Right pulley B",
      "Left hip",
      "Left knee",
      "Left pulley A",
      "Left pulley B",
    ]);
  });

  it("gives RMS errors in degrees and peaks as percent of the joint maximum or the pulley limits", () => {
    const [hip, knee, a, b] = summaryRows(report);
    expect(hip!.rmsErrorDeg).toBeCloseTo(1);
    expect(hip!.rmsComplianceDeg).toBeCloseTo(0.5);
    expect(hip!.torquePct).toBeCloseTo(50);
    expect(hip!.withinLimits).toBe(true);
    expect(knee!.withinLimits).toBe(false);
    expect(a!.torquePct).toBeCloseTo(26.1);
    expect(a!.speedPct).toBeCloseTo(50);
    expect(a!.rmsErrorDeg).toBeNull();
    expect(a!.peakMeanTorqueNm).toBe(8.09);
    expect(b!.withinLimits).toBe(false);
  });
});

describe("summarySection", () => {
  it("counts each leg's strides in words that agree with the number", () => {
    const text = summarySection({ ...report, strides: { right: 1, left: 2 } }).querySelector(".strides")!.textContent;
    expect(text).toContain("Right leg: 1 stride");
    expect(text).not.toContain("1 strides");
    expect(text).toContain("Left leg: 2 strides");
  });
});
