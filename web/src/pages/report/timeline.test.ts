import { describe, expect, it } from "vitest";
import type { SettingChange } from "../../api/client";
import { settingsText, timelineSeries } from "./timeline_series";

const values = (left: number, right: number, speed: number) => ({ assistance_left_pct: left, assistance_right_pct: right, gait_speed_km_h: speed, gait_period_s: 3.6 / speed });
const at = (s: number) => new Date(Date.UTC(2026, 2, 1, 9, 0, s)).toISOString();
const T0 = Date.UTC(2026, 2, 1, 9, 0, 0) / 1000;

function change(id: number, requestedS: number, requested: ReturnType<typeof values>, appliedS: number | null, state: SettingChange["state"]): SettingChange {
  return {
    id,
    session_id: 1,
    state,
    requested_by_id: 1,
    requested_at: at(requestedS),
    old: values(0, 0, 1),
    requested,
    applied: appliedS === null ? null : requested,
    applied_at: appliedS === null ? null : at(appliedS),
  };
}

describe("timelineSeries", () => {
  it("steps the requested values at each request and the applied ones at each read-back, held to the end", () => {
    const series = timelineSeries(
      [change(1, 0, values(50, 50, 2), 1, "APPLIED"), change(2, 10, values(60, 40, 2.5), null, "SUPERSEDED"), change(3, 12, values(70, 40, 2.5), 13, "APPLIED")],
      T0 + 30,
    );
    expect(series.t.map((t) => t - T0)).toEqual([0, 1, 10, 12, 13, 30]);
    expect(series.requestedLeftPct).toEqual([50, 50, 60, 70, 70, 70]);
    expect(series.appliedLeftPct).toEqual([null, 50, 50, 50, 70, 70]);
    expect(series.requestedSpeedKmH).toEqual([2, 2, 2.5, 2.5, 2.5, 2.5]);
    expect(series.appliedRightPct).toEqual([null, 50, 50, 50, 40, 40]);
  });

  it("keeps one point per moment (requested then applied at once gives the applied state)", () => {
    const series = timelineSeries([change(1, 5, values(30, 30, 1.5), 5, "APPLIED")], T0 + 5);
    expect(series.t.map((t) => t - T0)).toEqual([5]);
    expect(series.requestedLeftPct).toEqual([30]);
    expect(series.appliedLeftPct).toEqual([30]);
  });

  it("orders by time whatever order the changes come in and leaves out unparsable times", () => {
    const broken = { ...change(9, 0, values(1, 1, 1), null, "PENDING"), requested_at: "not a time" };
    const series = timelineSeries([change(2, 20, values(20, 20, 2), null, "PENDING"), broken, change(1, 10, values(10, 10, 1), null, "SUPERSEDED")], NaN);
    expect(series.t.map((t) => t - T0)).toEqual([10, 20]);
    expect(series.requestedLeftPct).toEqual([10, 20]);
    expect(series.appliedLeftPct).toEqual([null, null]);
  });

  it("is empty without changes", () => {
    expect(timelineSeries([], T0).t).toEqual([]);
  });
});

describe("settingsText", () => {
  it("says both legs' assistance and the speed, or a dash", () => {
    expect(settingsText(values(50, 62.4, 2))).toBe("L 50 % / R 62 % · 2.0 km/h");
    expect(settingsText(null)).toBe("—");
  });
});
