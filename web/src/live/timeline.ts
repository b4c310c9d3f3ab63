/**
 * `LiveTimeline`: telemetry frames into a `SampleRing`, with the rule that a chart never draws a line across
 * missing data. A break row goes in before a sample when the time since the previous sample exceeds
 * `GAP_S`, or when the stream was interrupted (socket reconnected, device link restored); device time going
 * backwards (the device restarted) empties the ring, since a chart's x values must increase.
 */
import { SampleRing } from "./ring";

/** Samples further apart than this (s) are not joined: at ≤ 50 Hz frames are ~0.02 s apart. */
export const GAP_S = 0.25;

export type AppendOutcome = "appended" | "appended-after-break" | "duplicate" | "reset";

/** Whether a break belongs between a sample at `previousS` and one at `nextS` (pure). */
export function needsBreak(previousS: number, nextS: number, gapS: number, interrupted: boolean): boolean {
  if (!Number.isFinite(previousS)) return false;
  return interrupted || nextS - previousS > gapS;
}

export class LiveTimeline {
  private interrupted = false;
  /** Frames refused so far because their time was missing or not a number. */
  rejected = 0;

  constructor(
    readonly ring: SampleRing,
    readonly gapS: number = GAP_S,
  ) {}

  /** The stream was interrupted (reconnect, link loss): the next sample starts a new line. */
  markInterrupted(): void {
    this.interrupted = true;
  }

  /** Adds one frame at device time `tS`; returns what happened to it. */
  append(tS: number | null | undefined, values: ArrayLike<number | null | undefined>): AppendOutcome | "rejected" {
    if (typeof tS !== "number" || !Number.isFinite(tS)) {
      this.rejected++;
      return "rejected";
    }
    const last = this.ring.newestTime();
    if (Number.isFinite(last) && tS === last) return "duplicate";
    if (Number.isFinite(last) && tS < last) {
      this.ring.clear();
      this.interrupted = false;
      this.ring.push(tS, values);
      return "reset";
    }
    const broken = needsBreak(last, tS, this.gapS, this.interrupted);
    this.interrupted = false;
    if (broken) this.ring.pushBreak(last + (tS - last) / 2);
    this.ring.push(tS, values);
    return broken ? "appended-after-break" : "appended";
  }
}
