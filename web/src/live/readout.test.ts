import { describe, expect, it } from "vitest";
import { gaitReadout, type GaitInput } from "./readout";

const walkingNow: GaitInput = {
  values: { walking: 1, gait_phase: 0.42 },
  strides: 12,
  stepsPerMin: 82.4,
  sessionState: "RUNNING",
  stale: false,
};

describe("gaitReadout", () => {
  it("shows every figure while the patient walks and the stream is live", () => {
    expect(gaitReadout(walkingNow)).toEqual({ strides: "12", cadence: "82", phase: "42 %", phaseFillPct: 42, walking: "walking" });
  });

  it("shows no cadence and no phase while paused, even if the last strikes were recent", () => {
    const paused = gaitReadout({ ...walkingNow, sessionState: "PAUSED" });
    expect(paused.cadence).toBe("—");
    expect(paused.phase).toBe("—");
    expect(paused.walking).toBe("standing");
    expect(paused.strides).toBe("12");
  });

  it("shows no cadence while the device says the patient stands", () => {
    const standing = gaitReadout({ ...walkingNow, values: { walking: 0, gait_phase: 0.1 } });
    expect(standing).toMatchObject({ cadence: "—", phase: "—", phaseFillPct: 0, walking: "standing" });
  });

  it("marks every momentary figure unknown together when the stream is stale", () => {
    const stale = gaitReadout({ ...walkingNow, stale: true });
    expect(stale).toEqual({ strides: "12", cadence: "—", phase: "—", phaseFillPct: 0, walking: "no live data" });
  });

  it("says nothing about walking before any telemetry", () => {
    expect(gaitReadout({ values: null, strides: null, stepsPerMin: null, sessionState: "CREATED", stale: false })).toEqual({
      strides: "—",
      cadence: "—",
      phase: "—",
      phaseFillPct: 0,
      walking: "",
    });
  });
});
