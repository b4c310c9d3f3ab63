import { describe, expect, it } from "vitest";
import { eigen2, phaseIndices, sdEllipse, type Covariance2 } from "./ellipse";

/** (p − c)ᵀ C⁻¹ (p − c): 1 on the 1-sd ellipse. */
function mahalanobis2(x: number, y: number, cx: number, cy: number, c: Covariance2): number {
  const [[a, b], [, d]] = c;
  const det = a * d - b * b;
  const dx = x - cx;
  const dy = y - cy;
  return (d * dx * dx - 2 * b * dx * dy + a * dy * dy) / det;
}

describe("eigen2", () => {
  it("gives the diagonal of a diagonal matrix, the larger first, with its axis", () => {
    expect(eigen2(4, 0, 1)).toEqual({ major: 4, minor: 1, angleRad: 0 });
    const tall = eigen2(1, 0, 9);
    expect(tall.major).toBe(9);
    expect(tall.minor).toBe(1);
    expect(Math.abs(tall.angleRad)).toBeCloseTo(Math.PI / 2);
  });

  it("finds the 45° axis of a correlated pair", () => {
    const e = eigen2(2, 1, 2);
    expect(e.major).toBeCloseTo(3);
    expect(e.minor).toBeCloseTo(1);
    expect(e.angleRad).toBeCloseTo(Math.PI / 4);
  });
});

describe("sdEllipse", () => {
  it("reaches one sd along each axis of an uncorrelated pair", () => {
    const e = sdEllipse(10, -2, [[4, 0], [0, 0.25]], 1, 4);
    expect(e.x.length).toBe(5);
    expect(e.x[0]).toBeCloseTo(12);
    expect(e.y[0]).toBeCloseTo(-2);
    expect(e.x[1]).toBeCloseTo(10);
    expect(e.y[1]).toBeCloseTo(-1.5);
    expect(e.x[4]).toBe(e.x[0]);
    expect(e.y[4]).toBe(e.y[0]);
  });

  it("puts every point of a correlated pair's outline at Mahalanobis distance k", () => {
    const c: Covariance2 = [[3, -1.2], [-1.2, 0.8]];
    const one = sdEllipse(1, 2, c);
    for (let i = 0; i < one.x.length; i++) expect(mahalanobis2(one.x[i]!, one.y[i]!, 1, 2, c)).toBeCloseTo(1, 9);
    const two = sdEllipse(1, 2, c, 2);
    for (let i = 0; i < two.x.length; i++) expect(mahalanobis2(two.x[i]!, two.y[i]!, 1, 2, c)).toBeCloseTo(4, 9);
  });

  it("draws a rank-deficient covariance as a line segment and refuses non-finite or negative variances", () => {
    const flat = sdEllipse(0, 0, [[1, 1], [1, 1 - 1e-17]], 1, 8);
    for (let i = 0; i < flat.x.length; i++) expect(flat.x[i]).toBeCloseTo(flat.y[i]!, 6);
    expect(sdEllipse(0, 0, [[NaN, 0], [0, 1]]).x).toEqual([]);
    expect(sdEllipse(0, NaN, [[1, 0], [0, 1]]).x).toEqual([]);
    expect(sdEllipse(0, 0, [[-1, 0], [0, 1]]).x).toEqual([]);
  });
});

describe("phaseIndices", () => {
  it("picks every 5 % of a 101-point grid, leaving out 100 % (the same phase as 0 %)", () => {
    const indices = phaseIndices(101, 5);
    expect(indices.length).toBe(20);
    expect(indices[0]).toBe(0);
    expect(indices[1]).toBe(5);
    expect(indices[19]).toBe(95);
  });

  it("maps percent onto a coarser grid without repeats, and gives nothing for nonsense", () => {
    expect(phaseIndices(11, 5)).toEqual([0, 1, 2, 3, 4, 5, 6, 7, 8, 9]);
    expect(phaseIndices(1, 5)).toEqual([]);
    expect(phaseIndices(101, 0)).toEqual([]);
  });
});
