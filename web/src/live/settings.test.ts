import { describe, expect, it } from "vitest";
import { confirmSummary, formatSetting, parseSettings, prescriptionBounds, settingsDiff } from "./settings";

const prescription = {
  assistance_left_min: 0.2,
  assistance_left_max: 0.8,
  assistance_right_min: 0.0,
  assistance_right_max: 0.6,
  gait_speed_min_km_h: 1.5,
  gait_speed_max_km_h: 3.0,
};

describe("prescription bounds", () => {
  it("turns the prescription's fractions into percent bounds", () => {
    expect(prescriptionBounds(prescription)).toEqual({
      assistance_left_pct: { min: 20, max: 80 },
      assistance_right_pct: { min: 0, max: 60 },
      gait_speed_km_h: { min: 1.5, max: 3.0 },
    });
    // 0.07 * 100 is 7.000000000000001 in floating point
    expect(prescriptionBounds({ ...prescription, assistance_left_min: 0.07 }).assistance_left_pct.min).toBe(7);
  });

  it("accepts values inside and names the field and bound of values outside", () => {
    const bounds = prescriptionBounds(prescription);
    const ok = parseSettings({ assistance_left_pct: "20", assistance_right_pct: "60", gait_speed_km_h: " 2.5 " }, bounds);
    expect(ok.problems).toEqual([]);
    expect(ok.values).toEqual({ assistance_left_pct: 20, assistance_right_pct: 60, gait_speed_km_h: 2.5 });
    const bad = parseSettings({ assistance_left_pct: "85", assistance_right_pct: "", gait_speed_km_h: "abc" }, bounds);
    expect(bad.values).toBeNull();
    expect(bad.problems).toEqual([
      { field: "assistance_left_pct", message: "Left assistance: 85 % is outside the prescription (20 % to 80 %)" },
      { field: "assistance_right_pct", message: "Right assistance: enter a number" },
      { field: "gait_speed_km_h", message: "Gait speed: enter a number" },
    ]);
  });
});

describe("the confirm step", () => {
  it("lists only what changes, old → new", () => {
    const old = { assistance_left_pct: 40, assistance_right_pct: 60, gait_speed_km_h: 2.0 };
    const next = { assistance_left_pct: 50, assistance_right_pct: 60, gait_speed_km_h: 2.5 };
    expect(confirmSummary(settingsDiff(old, next))).toEqual([
      "Left assistance: 40 % → 50 %",
      "Gait speed: 2.0 km/h → 2.5 km/h",
    ]);
    expect(settingsDiff(old, { ...old, gait_speed_km_h: 2.02 })).toEqual([]);
  });

  it("formats values the way the screen shows them", () => {
    expect(formatSetting("assistance_left_pct", 39.6)).toBe("40 %");
    expect(formatSetting("gait_speed_km_h", 2.5)).toBe("2.5 km/h");
    expect(formatSetting("gait_speed_km_h", null)).toBe("—");
  });
});

