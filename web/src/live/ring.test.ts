import { describe, expect, it } from "vitest";
import { SampleRing } from "./ring";

describe("SampleRing", () => {
  it("keeps rows oldest first and overwrites the oldest once full", () => {
    const ring = new SampleRing(3, 2);
    ring.push(1, [10, 20]);
    ring.push(2, [11, 21]);
    expect(ring.length).toBe(2);
    ring.push(3, [12, 22]);
    ring.push(4, [13, 23]);
    expect(ring.length).toBe(3);
    expect([ring.timeAt(0), ring.timeAt(1), ring.timeAt(2)]).toEqual([2, 3, 4]);
    expect(ring.valueAt(0, 1)).toBe(21);
    expect(ring.valueAt(2, 0)).toBe(13);
    expect(ring.newestTime()).toBe(4);
  });

  it("stores missing and non-finite values as NaN, and break rows as all NaN", () => {
    const ring = new SampleRing(4, 3);
    ring.push(1, [1, null, Infinity]);
    ring.pushBreak(1.5);
    expect(ring.valueAt(0, 0)).toBe(1);
    expect(ring.valueAt(0, 1)).toBeNaN();
    expect(ring.valueAt(0, 2)).toBeNaN();
    expect(ring.isBreak(0)).toBe(false);
    expect(ring.isBreak(1)).toBe(true);
  });

  it("finds the first row at or after a time", () => {
    const ring = new SampleRing(8, 1);
    for (let i = 0; i < 12; i++) ring.push(i * 0.5, [i]);
    // holds t = 2.0 .. 5.5
    expect(ring.firstIndexAtOrAfter(-1)).toBe(0);
    expect(ring.firstIndexAtOrAfter(2.0)).toBe(0);
    expect(ring.firstIndexAtOrAfter(2.1)).toBe(1);
    expect(ring.firstIndexAtOrAfter(5.5)).toBe(7);
    expect(ring.firstIndexAtOrAfter(6)).toBe(8);
  });

  it("copies a time window into reused arrays, scaled, NaN as null", () => {
    const ring = new SampleRing(5, 2);
    for (let i = 0; i < 7; i++) ring.push(i, [i, -i]);
    ring.pushBreak(6.5);
    ring.push(7, [7, NaN]);
    const x: number[] = [99, 99, 99, 99, 99, 99, 99, 99];
    const ys: (number | null)[][] = [[], []];
    const n = ring.copyWindow(4, [1, 0], [2, 10], x, ys);
    expect(n).toBe(5);
    expect(x).toEqual([4, 5, 6, 6.5, 7]);
    expect(ys[0]).toEqual([-8, -10, -12, null, null]);
    expect(ys[1]).toEqual([40, 50, 60, null, 70]);
    // the same arrays shrink and grow with the window
    expect(ring.copyWindow(100, [0], [1], x, [ys[0]!])).toBe(0);
    expect(x).toEqual([]);
  });

  it("gives times relative to an offset and the extent of the values written", () => {
    const ring = new SampleRing(4, 2);
    for (let i = 0; i < 6; i++) ring.push(i, [i, i === 4 ? NaN : -i]); // wraps: rows 2..5 held
    const x: number[] = [];
    const ys: (number | null)[][] = [[], []];
    const extent = { min: NaN, max: NaN };
    expect(ring.copyWindow(3, [0, 1], [1, 2], x, ys, 5, extent)).toBe(3);
    expect(x).toEqual([-2, -1, 0]);
    expect(ys).toEqual([
      [3, 4, 5],
      [-6, null, -10],
    ]);
    expect(extent).toEqual({ min: -10, max: 5 });
    ring.pushBreak(6);
    expect(ring.copyWindow(6, [0], [1], x, [ys[0]!], 6, extent)).toBe(1);
    expect(extent).toEqual({ min: Infinity, max: -Infinity }); // a break row only: no values
  });

  it("refuses mismatched column, scale and output counts and a bad size", () => {
    const ring = new SampleRing(4, 2);
    expect(() => ring.copyWindow(0, [0, 1], [1], [], [[], []])).toThrow(RangeError);
    expect(() => new SampleRing(1, 2)).toThrow(RangeError);
    expect(() => new SampleRing(4, 0)).toThrow(RangeError);
  });

  it("clear empties it", () => {
    const ring = new SampleRing(4, 1);
    ring.push(1, [1]);
    ring.clear();
    expect(ring.length).toBe(0);
    expect(ring.newestTime()).toBeNaN();
  });
});
