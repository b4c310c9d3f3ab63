import { afterEach, beforeEach, describe, expect, it, vi } from "vitest";
import { autoRefresh, refreshesItself } from "./auto_refresh";

describe("refreshesItself", () => {
  it("is true while the session records, false once stopped or unknown", () => {
    expect(refreshesItself("RUNNING")).toBe(true);
    expect(refreshesItself("PAUSED")).toBe(true);
    for (const state of ["STOPPED", "RECOVERED", "CREATED", null, undefined]) expect(refreshesItself(state)).toBe(false);
  });
});

describe("autoRefresh", () => {
  beforeEach(() => vi.useFakeTimers());
  afterEach(() => vi.useRealTimers());

  /** A load that reports the next of `states` (the last one repeats) and counts its calls. */
  function loader(states: (string | null)[]) {
    const calls = { n: 0 };
    const load = async () => states[Math.min(calls.n++, states.length - 1)]!;
    return { calls, load };
  }

  it("reloads every period while the session runs or is paused and stops once it is stopped", async () => {
    const { calls, load } = loader(["RUNNING", "PAUSED", "STOPPED"]);
    const refresh = autoRefresh(load, 10_000);
    await refresh.now();
    expect(calls.n).toBe(1);
    await vi.advanceTimersByTimeAsync(9_999);
    expect(calls.n).toBe(1);
    await vi.advanceTimersByTimeAsync(1);
    expect(calls.n).toBe(2);
    await vi.advanceTimersByTimeAsync(10_000);
    expect(calls.n).toBe(3); // STOPPED
    await vi.advanceTimersByTimeAsync(60_000);
    expect(calls.n).toBe(3);
  });

  it("loads no more once stopped (the page is left), even a load due or in flight", async () => {
    const { calls, load } = loader(["RUNNING"]);
    const refresh = autoRefresh(load, 10_000);
    const first = refresh.now();
    refresh.stop();
    await first;
    await vi.advanceTimersByTimeAsync(60_000);
    expect(calls.n).toBe(1);
    await refresh.now();
    expect(calls.n).toBe(1);
  });

  it("a manual load restarts the wait, and loads never overlap", async () => {
    let inFlight = 0;
    let most = 0;
    let calls = 0;
    const load = async () => {
      calls++;
      most = Math.max(most, ++inFlight);
      await new Promise((resolve) => setTimeout(resolve, 100));
      inFlight--;
      return "RUNNING";
    };
    const refresh = autoRefresh(load, 10_000);
    const a = refresh.now();
    const b = refresh.now(); // while the first runs: after it
    await vi.advanceTimersByTimeAsync(200);
    await Promise.all([a, b]);
    expect(calls).toBe(2);
    expect(most).toBe(1);
    await vi.advanceTimersByTimeAsync(5_000);
    const manual = refresh.now(); // the Refresh button, 5 s into the wait
    await vi.advanceTimersByTimeAsync(100);
    await manual;
    expect(calls).toBe(3);
    await vi.advanceTimersByTimeAsync(9_000); // 14 s after the second load, 9 s after the third: not yet
    expect(calls).toBe(3);
    await vi.advanceTimersByTimeAsync(1_200);
    expect(calls).toBe(4);
    refresh.stop();
  });

  it("treats a failed load as an unknown state: no automatic reload after it", async () => {
    let calls = 0;
    const refresh = autoRefresh(async () => {
      calls++;
      throw new Error("offline");
    }, 10_000);
    await refresh.now();
    await vi.advanceTimersByTimeAsync(60_000);
    expect(calls).toBe(1);
  });
});
