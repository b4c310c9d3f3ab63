/**
 * Torque–speed trajectories of the report (paper Fig. 10): mean (speed, torque) per phase point with its
 * 2×2 covariance, optionally normalised by the actuator limits, ν = (q̇/q̇_lim, τ/τ_lim), where the box
 * ‖ν‖∞ ≤ 1 is what one pulley's actuator can deliver (paper Eq. 6).
 */
import { phaseIndices, sdEllipse, type Covariance2, type Polygon } from "./ellipse";

export interface TorqueSpeed {
  speed_mean_rad_s: number[];
  torque_mean_nm: number[];
  /** Per phase point, the covariance of (speed, torque). */
  covariance: number[][][];
}

export interface Trajectory {
  speed: number[];
  torque: number[];
  covariance: Covariance2[];
}

/** The trajectory divided by (speed limit, torque limit); the covariance by their products (C' = D C D). */
export function normaliseTrajectory(ts: TorqueSpeed, speedLimit = 1, torqueLimit = 1): Trajectory {
  if (!(speedLimit > 0) || !(torqueLimit > 0)) throw new Error(`limits must be > 0: ${speedLimit}, ${torqueLimit}`);
  return {
    speed: ts.speed_mean_rad_s.map((s) => s / speedLimit),
    torque: ts.torque_mean_nm.map((t) => t / torqueLimit),
    covariance: ts.covariance.map((c) => {
      const [[ss, st], [ts_, tt]] = c as Covariance2;
      return [
        [ss / (speedLimit * speedLimit), st / (speedLimit * torqueLimit)],
        [ts_ / (speedLimit * torqueLimit), tt / (torqueLimit * torqueLimit)],
      ];
    }),
  };
}

/** The 1-sd ellipses of a trajectory every `stepPct` % of the gait phase. */
export function trajectoryEllipses(trajectory: Trajectory, stepPct = 5): Polygon[] {
  return phaseIndices(trajectory.speed.length, stepPct).map((i) =>
    sdEllipse(trajectory.speed[i]!, trajectory.torque[i]!, trajectory.covariance[i]!),
  );
}

/** The box ‖ν‖∞ ≤ 1 as a closed outline. */
export const LIMIT_BOX: Polygon = { x: [-1, 1, 1, -1, -1], y: [-1, -1, 1, 1, -1] };

/** A symmetric axis range covering every point of `polygons` with 10 % room, at least `minimum`. */
export function symmetricExtent(polygons: Polygon[], axis: "x" | "y", minimum: number): number {
  let extent = minimum;
  for (const polygon of polygons) {
    for (const value of polygon[axis]) if (Number.isFinite(value)) extent = Math.max(extent, Math.abs(value) * 1.1);
  }
  return extent;
}
