/**
 * The 1-sd ellipse of a 2×2 covariance (paper Fig. 10: "the standard deviation is represented in two
 * dimensional space by an ellipsoidal shape at each phase of walking"), from its eigen-decomposition.
 */

export type Covariance2 = [[number, number], [number, number]];

export interface Eigen2 {
  /** Larger eigenvalue. */
  major: number;
  /** Smaller eigenvalue. */
  minor: number;
  /** Angle of the major axis from the x axis, rad. */
  angleRad: number;
}

/** Eigenvalues and major-axis angle of the symmetric matrix [[a, b], [b, d]] (closed form). */
export function eigen2(a: number, b: number, d: number): Eigen2 {
  const mean = (a + d) / 2;
  const radius = Math.hypot((a - d) / 2, b);
  return { major: mean + radius, minor: mean - radius, angleRad: 0.5 * Math.atan2(2 * b, a - d) };
}

export interface Polygon {
  x: number[];
  y: number[];
}

/**
 * The closed outline (first point repeated last) of the `k`-sd ellipse of `covariance` about (cx, cy).
 * A covariance that is not a finite symmetric positive semi-definite matrix gives an empty outline; rounding
 * noise that makes an eigenvalue slightly negative is taken as 0.
 */
export function sdEllipse(cx: number, cy: number, covariance: Covariance2, k = 1, points = 40): Polygon {
  const [[a, b1], [b2, d]] = covariance;
  const b = (b1 + b2) / 2;
  if (![cx, cy, a, b, d].every(Number.isFinite) || a < 0 || d < 0) return { x: [], y: [] };
  const { major, minor, angleRad } = eigen2(a, b, d);
  const r1 = k * Math.sqrt(Math.max(major, 0));
  const r2 = k * Math.sqrt(Math.max(minor, 0));
  const cos = Math.cos(angleRad);
  const sin = Math.sin(angleRad);
  const x: number[] = [];
  const y: number[] = [];
  for (let i = 0; i <= points; i++) {
    const t = (2 * Math.PI * (i % points)) / points;
    const u = r1 * Math.cos(t);
    const v = r2 * Math.sin(t);
    x.push(cx + u * cos - v * sin);
    y.push(cy + u * sin + v * cos);
  }
  return { x, y };
}

/** Indices of the phase points every `stepPct` percent on an `n`-point 0–100 % grid, 100 % left out (= 0 %). */
export function phaseIndices(n: number, stepPct: number): number[] {
  if (n < 2 || !(stepPct > 0)) return [];
  const indices: number[] = [];
  for (let pct = 0; pct < 100 - 1e-9; pct += stepPct) {
    const index = Math.round((pct / 100) * (n - 1));
    if (index < n - 1) indices.push(index);
  }
  return [...new Set(indices)];
}
