/**
 * Torque–speed against the actuator limits (paper Fig. 4 and Fig. 10).
 *
 * A pulley's operating point is normalised by its actuator's limits, ν = (q̇/q̇_lim, τ/τ_lim); inside the box
 * ‖ν‖∞ ≤ 1 the actuator can deliver it (paper Eq. 6–8). The limits are `cowalk/actuator.py`'s (the report
 * JSON carries the same two under `limits`). Joints are shown in N·m and rad/s (Fig. 10b) against the
 * device's joint torque maxima (paper Table 1).
 */
import type { SampleRing } from "./ring";
import type { TorqueSpeedChannel } from "./channels";

/** τ_lim of one driving pulley, N·m (`cowalk.actuator.PULLEY_TORQUE_LIMIT_NM`). */
export const PULLEY_TORQUE_LIMIT_NM = 31.25;
/** q̇_lim of one driving pulley, rad/s (`cowalk.actuator.PULLEY_SPEED_LIMIT_RAD_S`). */
export const PULLEY_SPEED_LIMIT_RAD_S = 15.0;
/** The hip's largest torque, N·m (paper Table 1; `cowalk.actuator.HIP_TORQUE_MAX_NM`). */
export const HIP_TORQUE_MAX_NM = 62.0;
/** The knee's largest torque, (γa + γb)·τ_lim = 78.125 N·m (`cowalk.actuator.KNEE_TORQUE_MAX_NM`). */
export const KNEE_TORQUE_MAX_NM = 78.125;

/** The trail shown on the torque–speed charts, s of device time. */
export const TRAIL_S = 1.5;

export interface Limits {
  torqueNm: number;
  speedRadS: number;
}

export const PULLEY_LIMITS: Limits = { torqueNm: PULLEY_TORQUE_LIMIT_NM, speedRadS: PULLEY_SPEED_LIMIT_RAD_S };

/** ν of one value: `value / limit` (NaN when either is not finite or the limit is not > 0). */
export function normalised(value: number, limit: number): number {
  return Number.isFinite(value) && Number.isFinite(limit) && limit > 0 ? value / limit : NaN;
}

/** ‖ν‖∞ of a normalised (speed, torque) pair; NaN if either is NaN. */
export function infinityNorm(nuSpeed: number, nuTorque: number): number {
  return Math.max(Math.abs(nuSpeed), Math.abs(nuTorque));
}

/** Whether a normalised point lies outside the box ‖ν‖∞ ≤ 1 (the actuator cannot deliver it). */
export function outsideBox(nuSpeed: number, nuTorque: number): boolean {
  return infinityNorm(nuSpeed, nuTorque) > 1;
}

/** Whether a joint torque exceeds that joint's maximum (`joint` is "hip" or "knee"). */
export function beyondJointMax(joint: string, torqueNm: number): boolean {
  const max = joint === "knee" ? KNEE_TORQUE_MAX_NM : HIP_TORQUE_MAX_NM;
  return Math.abs(torqueNm) > max;
}

/**
 * A symmetric axis half-range: `minimum` or the data's largest |value| with 10 % room, rounded up to a
 * multiple of `step` so it does not jitter frame to frame, and capped at `maximum`.
 */
export function symmetricRange(maxAbs: number, minimum: number, maximum: number, step: number): number {
  if (!Number.isFinite(maxAbs) || maxAbs * 1.1 <= minimum) return minimum;
  return Math.min(maximum, Math.ceil((maxAbs * 1.1) / step) * step);
}

/**
 * Largest |speed| and |torque| over the trail (rows with time ≥ `fromS`) of `channels`, each divided by
 * `limits` when given (normalised charts). NaN rows are skipped; no allocation.
 */
export function trailExtent(
  ring: SampleRing,
  fromS: number,
  channels: readonly TorqueSpeedChannel[],
  limits: Limits | null,
  out: { speed: number; torque: number },
): { speed: number; torque: number } {
  let speed = 0;
  let torque = 0;
  const start = ring.firstIndexAtOrAfter(fromS);
  for (let i = start; i < ring.length; i++) {
    for (const ch of channels) {
      let s = ring.valueAt(i, ch.speedColumn);
      let t = ring.valueAt(i, ch.torqueColumn);
      if (limits) {
        s = normalised(s, limits.speedRadS);
        t = normalised(t, limits.torqueNm);
      }
      if (Math.abs(s) > speed) speed = Math.abs(s);
      if (Math.abs(t) > torque) torque = Math.abs(t);
    }
  }
  out.speed = speed;
  out.torque = torque;
  return out;
}
