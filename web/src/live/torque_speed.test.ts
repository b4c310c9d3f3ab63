import { describe, expect, it } from "vitest";
import { column, pulleyChannels } from "./channels";
import { SampleRing } from "./ring";
import {
  beyondJointMax,
  infinityNorm,
  KNEE_TORQUE_MAX_NM,
  normalised,
  outsideBox,
  PULLEY_LIMITS,
  PULLEY_SPEED_LIMIT_RAD_S,
  PULLEY_TORQUE_LIMIT_NM,
  symmetricRange,
  trailExtent,
} from "./torque_speed";
import { RING_COLUMNS } from "./channels";

describe("pulley normalisation", () => {
  it("divides by the actuator limits of cowalk/actuator.py", () => {
    expect(PULLEY_TORQUE_LIMIT_NM).toBe(31.25);
    expect(PULLEY_SPEED_LIMIT_RAD_S).toBe(15);
    // the paper's peak averaged pulley torque, 8.09 N·m, is 26 % of τ_lim
    expect(normalised(8.09, PULLEY_TORQUE_LIMIT_NM)).toBeCloseTo(0.2589, 4);
    expect(normalised(-7.5, PULLEY_SPEED_LIMIT_RAD_S)).toBe(-0.5);
    expect(normalised(NaN, 15)).toBeNaN();
    expect(normalised(1, 0)).toBeNaN();
  });

  it("marks points outside the box |ν|∞ ≤ 1", () => {
    expect(infinityNorm(-0.3, 0.8)).toBe(0.8);
    expect(outsideBox(0.99, -1)).toBe(false);
    expect(outsideBox(0.2, -1.01)).toBe(true);
    expect(outsideBox(1.2, 0)).toBe(true);
    expect(outsideBox(NaN, 0.1)).toBe(false);
  });

  it("marks joint torques beyond the joint's maximum", () => {
    expect(beyondJointMax("knee", KNEE_TORQUE_MAX_NM - 0.1)).toBe(false);
    expect(beyondJointMax("knee", -80)).toBe(true);
    expect(beyondJointMax("hip", 63)).toBe(true);
    expect(beyondJointMax("hip", 61)).toBe(false);
  });
});

describe("symmetricRange", () => {
  it("keeps the minimum for small data, rounds up to the step, caps at the maximum", () => {
    expect(symmetricRange(0.5, 1.25, 4, 0.25)).toBe(1.25);
    expect(symmetricRange(1.3, 1.25, 4, 0.25)).toBe(1.5);
    expect(symmetricRange(100, 1.25, 4, 0.25)).toBe(4);
    expect(symmetricRange(NaN, 1.25, 4, 0.25)).toBe(1.25);
  });
});

describe("trailExtent", () => {
  it("finds the largest normalised torque and speed over the trail only", () => {
    const ring = new SampleRing(32, RING_COLUMNS.length);
    const row = new Array<number>(RING_COLUMNS.length).fill(0);
    row[column("left_pulley_b_torque_nm")] = 40; // old: outside the trail
    ring.push(0, row);
    row.fill(0);
    row[column("right_pulley_a_torque_nm")] = -15.625;
    row[column("left_pulley_b_velocity_rad_s")] = 7.5;
    ring.push(2, row);
    ring.pushBreak(2.1);
    const out = trailExtent(ring, 1, pulleyChannels(), PULLEY_LIMITS, { speed: 0, torque: 0 });
    expect(out.torque).toBeCloseTo(0.5, 9);
    expect(out.speed).toBeCloseTo(0.5, 9);
    const raw = trailExtent(ring, 1, pulleyChannels(), null, { speed: 0, torque: 0 });
    expect(raw.torque).toBeCloseTo(15.625, 9);
  });
});
