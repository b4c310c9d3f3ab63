import { describe, expect, it } from "vitest";
import { bandChart, bandSeries, DEG_PER_RAD, withAlpha } from "./band";

describe("bandSeries", () => {
  it("gives mean − sd and mean + sd, scaled (rad to degrees)", () => {
    const band = bandSeries({ mean: [0, Math.PI / 2], sd: [Math.PI / 180, 0] }, DEG_PER_RAD);
    expect(band.mean[1]).toBeCloseTo(90);
    expect(band.lower[0]).toBeCloseTo(-1);
    expect(band.upper[0]).toBeCloseTo(1);
    expect(band.lower[1]).toBeCloseTo(90);
  });

  it("keeps the lower edge below the upper whatever the sign of the scale", () => {
    const band = bandSeries({ mean: [1], sd: [0.5] }, -2);
    expect(band.mean[0]).toBe(-2);
    expect(band.lower[0]).toBe(-3);
    expect(band.upper[0]).toBe(-1);
  });

  it("refuses a profile whose mean and sd differ in length", () => {
    expect(() => bandSeries({ mean: [1, 2], sd: [1] })).toThrow(/differ in length/);
  });
});

describe("bandChart", () => {
  it("lays out phase in percent, then mean, lower and upper per line, with a band from upper to lower", () => {
    const chart = bandChart(
      [0, 0.5, 1],
      [
        { label: "Desired", colour: "#5b6675", profile: { mean: [1, 2, 3], sd: [0, 0, 0] } },
        { label: "Actual", colour: "#1f6feb", profile: { mean: [4, 5, 6], sd: [1, 1, 1] } },
      ],
    );
    expect(chart.data[0]).toEqual([0, 50, 100]);
    expect(chart.data.length).toBe(7);
    expect(chart.series.map((s) => s.label)).toEqual(["Gait phase (%)", "Desired", "Desired − sd", "Desired + sd", "Actual", "Actual − sd", "Actual + sd"]);
    expect(chart.bands.map((b) => b.series)).toEqual([
      [3, 2],
      [6, 5],
    ]);
    expect(chart.data[5]).toEqual([3, 4, 5]);
    expect(chart.data[6]).toEqual([5, 6, 7]);
    expect(chart.bands[1]!.fill).toBe("rgba(31, 111, 235, 0.18)");
  });
});

describe("withAlpha", () => {
  it("turns #rrggbb into rgba and refuses other notations", () => {
    expect(withAlpha("#bf3989", 0.5)).toBe("rgba(191, 57, 137, 0.5)");
    expect(() => withAlpha("blue", 0.5)).toThrow(/expected a colour/);
  });
});
