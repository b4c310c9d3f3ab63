import { afterEach, beforeEach, describe, expect, it, vi } from "vitest";
import { debounce, designQuery } from "./design_query";

describe("designQuery", () => {
  it("sends the limits as typed and the assisted share as a fraction", () => {
    const { query, errors } = designQuery({ tau_lim_nm: "31.25", qdot_lim_rad_s: " 7.49 ", body_mass_kg: "100", assist_fraction: "60" });
    expect(errors.size).toBe(0);
    expect(new URLSearchParams(query).get("qdot_lim_rad_s")).toBe("7.49");
    expect(new URLSearchParams(query).get("assist_fraction")).toBe("0.6");
  });

  it("leaves blank fields to the server's defaults", () => {
    expect(designQuery({ tau_lim_nm: "", qdot_lim_rad_s: "12" }).query).toBe("qdot_lim_rad_s=12");
  });

  it("names a field that is not a number or is out of bounds, with the bounds and unit", () => {
    const { errors } = designQuery({ tau_lim_nm: "abc", qdot_lim_rad_s: "2", body_mass_kg: "100", assist_fraction: "100" });
    expect(errors.get("tau_lim_nm")).toMatch(/enter a number/);
    expect(errors.get("qdot_lim_rad_s")).toBe("Pulley speed limit q̇_lim: must be between 5 and 50 rad/s");
    expect(errors.has("assist_fraction")).toBe(false);
  });
});

describe("debounce", () => {
  beforeEach(() => vi.useFakeTimers());
  afterEach(() => vi.useRealTimers());

  it("calls once, with the last arguments, after the burst ends", () => {
    const seen: number[] = [];
    const later = debounce((n: number) => seen.push(n), 400);
    later.call(1);
    vi.advanceTimersByTime(300);
    later.call(2);
    vi.advanceTimersByTime(399);
    expect(seen).toEqual([]);
    vi.advanceTimersByTime(1);
    expect(seen).toEqual([2]);
  });

  it("does nothing once cancelled", () => {
    const seen: number[] = [];
    const later = debounce((n: number) => seen.push(n), 400);
    later.call(1);
    later.cancel();
    vi.advanceTimersByTime(1000);
    expect(seen).toEqual([]);
  });
});
