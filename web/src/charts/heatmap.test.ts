import { describe, expect, it } from "vitest";
import { cellEdges, colourAt, colourDomain, domainFraction, linearMap, tickDigits, ticks } from "./heatmap";

describe("colourAt", () => {
  it("runs from viridis dark blue to yellow, clamped, with grey for missing values", () => {
    expect(colourAt(0)).toEqual([68, 1, 84]);
    expect(colourAt(1)).toEqual([253, 231, 37]);
    expect(colourAt(-5)).toEqual(colourAt(0));
    expect(colourAt(7)).toEqual(colourAt(1));
    expect(colourAt(NaN)).toEqual([160, 160, 160]);
  });

  it("gets lighter as the value rises (readable without colour)", () => {
    const luminance = ([r, g, b]: number[]) => 0.2126 * r! + 0.7152 * g! + 0.0722 * b!;
    let previous = -1;
    for (let t = 0; t <= 1; t += 0.05) {
      const now = luminance(colourAt(t));
      expect(now).toBeGreaterThan(previous);
      previous = now;
    }
  });
});

describe("colourDomain", () => {
  it("spans the lowest value to the 90th percentile, so a few huge costs do not wash out the valley", () => {
    const values = [[...Array(9).keys()].map((i) => i + 1), [1000]];
    expect(colourDomain(values)).toEqual({ low: 1, high: 9 });
    expect(domainFraction(5, { low: 1, high: 9 })).toBe(0.5);
    expect(domainFraction(1000, { low: 1, high: 9 })).toBe(1);
  });

  it("ignores missing values and copes with a flat field", () => {
    expect(colourDomain([[NaN, 2, 2]])).toEqual({ low: 2, high: 3 });
    expect(colourDomain([])).toEqual({ low: 0, high: 1 });
  });
});

describe("grid geometry", () => {
  it("puts cell edges halfway between grid values and half a step beyond the ends", () => {
    expect(cellEdges([1, 2, 4])).toEqual([0.5, 1.5, 3, 5]);
    expect(cellEdges([2])).toEqual([1.5, 2.5]);
  });

  it("maps data to pixels linearly, either way round", () => {
    const py = linearMap(0, 4, 400, 0);
    expect(py(0)).toBe(400);
    expect(py(1)).toBe(300);
  });

  it("picks round ticks on 1-2-5 steps", () => {
    expect(ticks(0, 4, 8)).toEqual([0, 0.5, 1, 1.5, 2, 2.5, 3, 3.5, 4]);
    expect(ticks(1.84, 3.6, 6)).toEqual([2, 2.5, 3, 3.5]);
    expect(ticks(2, 2)).toEqual([2]);
  });
});

describe("tickDigits", () => {
  it("shows as many decimals as tell neighbouring ticks apart", () => {
    expect(tickDigits([0, 0.5, 1])).toBe(1);
    expect(tickDigits([2, 2.05, 2.1])).toBe(2);
    expect(tickDigits([0, 2, 4])).toBe(0);
    expect(tickDigits([3])).toBe(1);
  });
});
