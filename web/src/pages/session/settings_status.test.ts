import { describe, expect, it } from "vitest";
import type { Session, SettingChange } from "../../api/client";
import { settingsStatus } from "./settings_panel";

const values = (left: number, right: number, speed: number) => ({
  assistance_left_pct: left,
  assistance_right_pct: right,
  gait_speed_km_h: speed,
  gait_period_s: 1.0,
});

const running = { state: "RUNNING", applied_at: null } as unknown as Session;

function change(state: SettingChange["state"], applied: ReturnType<typeof values> | null, error: string | null = null): SettingChange {
  return { state, requested: values(80, 50, 2.0), applied, error } as unknown as SettingChange;
}

describe("settingsStatus", () => {
  it("says a change is ramping, with where each value is and where it goes, until the read-back equals it", () => {
    expect(settingsStatus(running, change("PENDING", values(99, 50, 2.0)), true)).toBe(
      "Ramping: left 99 → 80 %, right 50 → 50 %, 2.0 → 2.0 km/h",
    );
  });

  it("says pending before the first read-back", () => {
    expect(settingsStatus(running, change("PENDING", null), true)).toBe("Pending: waiting for the device to apply…");
  });

  it("says why a change was not applied in the panel itself", () => {
    expect(settingsStatus(running, change("FAILED", null, "No SDO response received"), true)).toBe(
      "Not applied: No SDO response received",
    );
    expect(settingsStatus(running, change("EXPIRED", null, null), true)).toBe(
      "Not applied: it did not reach the device in time",
    );
  });
});
