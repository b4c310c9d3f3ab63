import { describe, expect, it } from "vitest";
import { angleRangeDeg } from "./angle_range";

describe("angleRangeDeg", () => {
  const range = (min: number, max: number) => ({ ...angleRangeDeg(min, max, { low: NaN, high: NaN }) });

  it("stays at −30…80° while walking angles stay inside", () => {
    expect(range(-12.3, 64.9)).toEqual({ low: -30, high: 80 });
    expect(range(-30, 80)).toEqual({ low: -30, high: 80 });
  });

  it("widens in 10° steps when data leaves it", () => {
    expect(range(-31, 80.5)).toEqual({ low: -40, high: 90 });
    expect(range(-95, 120)).toEqual({ low: -100, high: 120 });
  });

  it("keeps the fixed range when there is no data (an empty or all-gap window)", () => {
    expect(range(Infinity, -Infinity)).toEqual({ low: -30, high: 80 });
    expect(range(NaN, NaN)).toEqual({ low: -30, high: 80 });
  });

  it("writes into the object it is given (no allocation per frame)", () => {
    const out = { low: 0, high: 0 };
    expect(angleRangeDeg(0, 10, out)).toBe(out);
  });
});
