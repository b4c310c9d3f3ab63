/**
 * The gait figures under the charts (strides, cadence, gait phase, walking) from the latest telemetry, the
 * session's state and whether the stream is stale: one decision, so no figure looks live while another says
 * the stream stopped.
 *
 * - Stale (`staleness()` in `link_chain.ts` decides): cadence and gait phase read "—" (a moment's value that
 *   no longer holds), walking reads "no live data"; the stride count (a running total) keeps its last value,
 *   and the page marks it, the state and the applied settings as last known.
 * - Not walking (standing, or the session is not RUNNING): no cadence and no gait phase.
 */

export interface GaitInput {
  /** The latest telemetry's values by channel (null: none yet). */
  values: Readonly<Record<string, number | null | undefined>> | null;
  /** The stride counter's running total (null: unknown). */
  strides: number | null;
  /** The cadence meter's steps per minute (null: unknown). */
  stepsPerMin: number | null;
  /** The session's state word (null: not loaded). */
  sessionState: string | null;
  stale: boolean;
}

export interface GaitReadout {
  strides: string;
  cadence: string;
  phase: string;
  /** The phase bar's fill, 0–100. */
  phaseFillPct: number;
  walking: string;
}

const NONE = "—";

export function gaitReadout(input: GaitInput): GaitReadout {
  const strides = input.strides === null ? NONE : String(input.strides);
  if (input.stale) return { strides, cadence: NONE, phase: NONE, phaseFillPct: 0, walking: "no live data" };
  const flag = input.values?.["walking"];
  const known = typeof flag === "number" && Number.isFinite(flag);
  const walks = known && flag >= 0.5 && input.sessionState === "RUNNING";
  const walking = !known ? "" : walks ? "walking" : "standing";
  if (!walks) return { strides, cadence: NONE, phase: NONE, phaseFillPct: 0, walking };
  const phase = input.values?.["gait_phase"];
  const phaseKnown = typeof phase === "number" && Number.isFinite(phase);
  return {
    strides,
    cadence: input.stepsPerMin === null ? NONE : input.stepsPerMin.toFixed(0),
    phase: phaseKnown ? `${Math.round(phase * 100)} %` : NONE,
    phaseFillPct: phaseKnown ? Math.min(100, Math.max(0, phase * 100)) : 0,
    walking,
  };
}
