/**
 * Stride count and cadence from the live stream.
 *
 * Cadence is steps per minute, a step being a heel strike of either leg (the stream's `stride` events, found
 * by the server at full rate). It is measured over the last `CADENCE_STRIKES` strikes and reads as unknown
 * (null) once no strike came for `CADENCE_TIMEOUT_S` of device time (the patient stopped walking).
 *
 * The device's `stride_count` is one byte (right heel strikes since the device started, modulo 256):
 * `StrideCounter` unwraps it so the count shown keeps rising past 255.
 */

export const CADENCE_STRIKES = 8;
export const CADENCE_TIMEOUT_S = 4.0;
const COUNTER_MODULUS = 256;

export class CadenceMeter {
  private readonly times: number[] = [];

  constructor(
    readonly strikes: number = CADENCE_STRIKES,
    readonly timeoutS: number = CADENCE_TIMEOUT_S,
  ) {}

  /** A heel strike of either leg at device time `tS`; strikes out of order (older than the last) are ignored. */
  addStrike(tS: number): void {
    if (!Number.isFinite(tS)) return;
    const last = this.times[this.times.length - 1];
    if (last !== undefined && tS < last) {
      // Device time went back (the device restarted): start over.
      if (last - tS > this.timeoutS) this.times.length = 0;
      else return;
    }
    this.times.push(tS);
    if (this.times.length > this.strikes) this.times.shift();
  }

  reset(): void {
    this.times.length = 0;
  }

  /** Steps per minute at device time `nowS`, or null: fewer than 2 strikes, or none for `timeoutS`. */
  stepsPerMin(nowS: number): number | null {
    const n = this.times.length;
    if (n < 2) return null;
    const first = this.times[0]!;
    const last = this.times[n - 1]!;
    if (Number.isFinite(nowS) && nowS - last > this.timeoutS) return null;
    if (last <= first) return null;
    return ((n - 1) / (last - first)) * 60;
  }
}

/** Unwraps a modulo-256 device counter: `StrideCounter.update(raw)` returns the running total. */
export class StrideCounter {
  private lastRaw: number | null = null;
  private total = 0;

  update(raw: number | null | undefined): number | null {
    if (typeof raw !== "number" || !Number.isFinite(raw)) return this.lastRaw === null ? null : this.total;
    const value = Math.round(raw) % COUNTER_MODULUS;
    if (this.lastRaw === null) {
      this.total = value;
    } else {
      this.total += (value - this.lastRaw + COUNTER_MODULUS) % COUNTER_MODULUS;
    }
    this.lastRaw = value;
    return this.total;
  }

  get count(): number | null {
    return this.lastRaw === null ? null : this.total;
  }
}
