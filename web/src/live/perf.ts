/**
 * Draw-loop diagnostics for the benchmark: `window.__cowalkSessionPerf = { draws, drawMs }`.
 *
 * - `draws`: redraws of the session screen's charts since the page opened (a redraw happens in an animation
 *   frame only when new telemetry arrived).
 * - `drawMs`: how long each of the last `PERF_KEEP` redraws took (ms, `performance.now()` around the
 *   synchronous uPlot commit and the torque–speed canvases), oldest first.
 *
 * Read by `benchmarks/` through the browser; nothing in the dashboard depends on it.
 */

export const PERF_KEEP = 600;

export interface SessionPerf {
  draws: number;
  drawMs: number[];
}

export function newPerf(): SessionPerf {
  return { draws: 0, drawMs: [] };
}

/** Counts one redraw that took `ms`, keeping only the last `keep` durations. */
export function recordDraw(perf: SessionPerf, ms: number, keep: number = PERF_KEEP): void {
  perf.draws++;
  perf.drawMs.push(ms);
  if (perf.drawMs.length > keep) perf.drawMs.splice(0, perf.drawMs.length - keep);
}

declare global {
  interface Window {
    __cowalkSessionPerf?: SessionPerf;
  }
}
