/**
 * The report's automatic refresh: while its session records (RUNNING or PAUSED) the report is re-read every
 * `REPORT_REFRESH_MS`; once the session is STOPPED (or anything else) it stays as it is. The Refresh button
 * reloads at once and restarts the wait. Loads never overlap: a request while one runs waits for it.
 */

/** How often a recording session's report is re-read, ms. */
export const REPORT_REFRESH_MS = 10_000;

const RECORDING = new Set(["RUNNING", "PAUSED"]);

/** Whether a report of a session in `state` (null: unknown, it could not be read) is re-read by itself. */
export function refreshesItself(state: string | null | undefined): boolean {
  return state !== null && state !== undefined && RECORDING.has(state);
}

export interface AutoRefresh {
  /** Loads now (the first load too); resolves when that load is done. */
  now(): Promise<void>;
  /** Stops for good: no further load starts (the page is left). */
  stop(): void;
}

/**
 * Runs `load` now and again `periodMs` after each load whose session state (what `load` resolves to)
 * `refreshesItself`. A `load` that throws counts as an unknown state (no further automatic load).
 */
export function autoRefresh(load: () => Promise<string | null>, periodMs: number = REPORT_REFRESH_MS): AutoRefresh {
  let timer: ReturnType<typeof setTimeout> | undefined;
  let running: Promise<void> | null = null;
  let stopped = false;

  const run = async (): Promise<void> => {
    clearTimeout(timer);
    timer = undefined;
    let state: string | null = null;
    try {
      state = await load();
    } catch {
      state = null;
    }
    if (!stopped && refreshesItself(state)) timer = setTimeout(() => void now(), periodMs);
  };

  const now = (): Promise<void> => {
    if (stopped) return Promise.resolve();
    if (running) return running.then(now);
    running = run().finally(() => (running = null));
    return running;
  };

  return {
    now,
    stop() {
      stopped = true;
      clearTimeout(timer);
      timer = undefined;
    },
  };
}
