import { describe, expect, it } from "vitest";
import { SampleRing } from "./ring";
import { GAP_S, LiveTimeline, needsBreak } from "./timeline";

function rows(ring: SampleRing): (number | "break")[] {
  const out: (number | "break")[] = [];
  for (let i = 0; i < ring.length; i++) out.push(ring.isBreak(i) ? "break" : ring.timeAt(i));
  return out;
}

describe("needsBreak", () => {
  it("breaks beyond the gap threshold or after an interruption, never before the first sample", () => {
    expect(needsBreak(1.0, 1.02, GAP_S, false)).toBe(false);
    expect(needsBreak(1.0, 1.0 + GAP_S, GAP_S, false)).toBe(false);
    expect(needsBreak(1.0, 1.0 + GAP_S + 0.001, GAP_S, false)).toBe(true);
    expect(needsBreak(1.0, 1.02, GAP_S, true)).toBe(true);
    expect(needsBreak(NaN, 5, GAP_S, true)).toBe(false);
  });
});

describe("LiveTimeline", () => {
  it("joins samples 20 ms apart and puts a null break into a 0.5 s gap", () => {
    const timeline = new LiveTimeline(new SampleRing(16, 1));
    expect(timeline.append(1.0, [1])).toBe("appended");
    expect(timeline.append(1.02, [2])).toBe("appended");
    expect(timeline.append(1.52, [3])).toBe("appended-after-break");
    expect(rows(timeline.ring)).toEqual([1.0, 1.02, "break", 1.52]);
    expect(timeline.ring.timeAt(2)).toBeCloseTo(1.27, 9);
  });

  it("breaks the line after a reconnect even when the samples are close in time", () => {
    const timeline = new LiveTimeline(new SampleRing(16, 1));
    timeline.append(1.0, [1]);
    timeline.markInterrupted();
    expect(timeline.append(1.02, [2])).toBe("appended-after-break");
    expect(timeline.append(1.04, [3])).toBe("appended");
    expect(rows(timeline.ring)).toEqual([1.0, "break", 1.02, 1.04]);
  });

  it("an interruption before any data adds no break", () => {
    const timeline = new LiveTimeline(new SampleRing(16, 1));
    timeline.markInterrupted();
    expect(timeline.append(3.0, [1])).toBe("appended");
    expect(rows(timeline.ring)).toEqual([3.0]);
  });

  it("skips a repeated frame and starts over when device time goes back", () => {
    const timeline = new LiveTimeline(new SampleRing(16, 1));
    timeline.append(5.0, [1]);
    expect(timeline.append(5.0, [1])).toBe("duplicate");
    expect(timeline.append(0.5, [2])).toBe("reset");
    expect(rows(timeline.ring)).toEqual([0.5]);
  });

  it("refuses frames without a time and counts them", () => {
    const timeline = new LiveTimeline(new SampleRing(16, 1));
    expect(timeline.append(null, [1])).toBe("rejected");
    expect(timeline.append(NaN, [1])).toBe("rejected");
    expect(timeline.rejected).toBe(2);
    expect(timeline.ring.length).toBe(0);
  });

  it("the copied window has a null wherever a gap was, so no line crosses it", () => {
    const timeline = new LiveTimeline(new SampleRing(64, 1), 0.25);
    for (let i = 0; i < 10; i++) timeline.append(i * 0.02, [i]);
    for (let i = 0; i < 10; i++) timeline.append(2 + i * 0.02, [10 + i]);
    const x: number[] = [];
    const y: (number | null)[] = [];
    timeline.ring.copyWindow(0, [0], [1], x, [y]);
    expect(y.filter((v) => v === null)).toHaveLength(1);
    const at = y.indexOf(null);
    expect(x[at - 1]).toBeCloseTo(0.18, 9);
    expect(x[at + 1]).toBe(2);
    for (let i = 1; i < x.length; i++) expect(x[i]!).toBeGreaterThan(x[i - 1]!);
  });
});
