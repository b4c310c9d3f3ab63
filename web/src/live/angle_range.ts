/** The live angle charts' y range (pure; unit-tested). */

/** The y range of an angle chart, degrees: a fixed −30…80 (hip and knee in walking stay inside), widened in
 * 10° steps while data leaves it, so uPlot's axes are recomputed only when the range really changes. */
export function angleRangeDeg(min: number, max: number, out: { low: number; high: number }): { low: number; high: number } {
  out.low = Number.isFinite(min) ? Math.min(-30, Math.floor(min / 10) * 10) : -30;
  out.high = Number.isFinite(max) ? Math.max(80, Math.ceil(max / 10) * 10) : 80;
  return out;
}
