import { describe, expect, it } from "vitest";
import { alarmLine, bannerAlarms, bannerWorst, foldedLabel, keyedOrder, summaryLine } from "./alarms";

const alarm = (id: number, severity: string, raised: string, extra: object = {}) => ({
  id,
  severity,
  text: `alarm ${id}`,
  raised_at: raised,
  acknowledged_at: null,
  ...extra,
});

describe("bannerAlarms", () => {
  it("shows unacknowledged alarms, critical first, newest first", () => {
    const shown = bannerAlarms([
      alarm(1, "warning", "2026-01-01T10:00:00Z"),
      alarm(2, "critical", "2026-01-01T09:00:00Z"),
      alarm(3, "warning", "2026-01-01T11:00:00Z"),
      alarm(4, "critical", "2026-01-01T12:00:00Z", { acknowledged_at: "2026-01-01T12:01:00Z" }),
      alarm(5, "info", "2026-01-01T13:00:00Z"),
    ]);
    expect(shown.map((a) => a.id)).toEqual([2, 3, 1, 5]);
  });

  it("lists conditions raised now before cleared ones, whatever their worst severity, most recently seen first", () => {
    const shown = bannerAlarms([
      alarm(1, "critical", "2026-01-01T09:00:00Z", { cleared_at: "2026-01-01T09:30:00Z", count: 37, last_seen_at: "2026-01-01T09:29:00Z" }),
      alarm(2, "warning", "2026-01-01T10:00:00Z"),
      alarm(3, "warning", "2026-01-01T08:00:00Z", { count: 4, last_seen_at: "2026-01-01T11:00:00Z" }),
    ]);
    expect(shown.map((a) => a.id)).toEqual([3, 2, 1]);
  });
});

describe("keyedOrder", () => {
  const ids = (xs: readonly { id: number }[]) => xs.map((a) => a.id);

  it("lists the first load as given, every alarm added", () => {
    const fresh = [alarm(2, "critical", "t"), alarm(3, "warning", "t"), alarm(1, "warning", "t")];
    const diff = keyedOrder([], fresh);
    expect(ids(diff.order)).toEqual([2, 3, 1]);
    expect(diff.added).toEqual([2, 3, 1]);
    expect(diff.removed).toEqual([]);
  });

  it("keeps shown alarms in place even when a more severe or newer one arrives, which joins at the end", () => {
    const diff = keyedOrder([3, 1], [alarm(9, "critical", "t"), alarm(3, "warning", "t"), alarm(1, "warning", "t")]);
    expect(ids(diff.order)).toEqual([3, 1, 9]);
    expect(diff.added).toEqual([9]);
    expect(diff.removed).toEqual([]);
  });

  it("drops alarms the server no longer lists and closes the gap without reordering the rest", () => {
    const diff = keyedOrder([5, 3, 1, 7], [alarm(1, "warning", "t"), alarm(7, "info", "t"), alarm(5, "critical", "t")]);
    expect(ids(diff.order)).toEqual([5, 1, 7]);
    expect(diff.removed).toEqual([3]);
    expect(diff.added).toEqual([]);
  });

  it("hands back the fresh objects (updated text or cleared state) for kept ids", () => {
    const cleared = alarm(4, "warning", "t", { cleared_at: "2026-01-01T10:00:05Z" });
    const diff = keyedOrder([4], [cleared]);
    expect(diff.order[0]).toBe(cleared);
  });

  it("lists a duplicated id once", () => {
    const diff = keyedOrder([2, 2], [alarm(2, "info", "t"), alarm(2, "info", "t"), alarm(6, "info", "t"), alarm(6, "info", "t")]);
    expect(ids(diff.order)).toEqual([2, 6]);
    expect(diff.added).toEqual([6]);
  });

  it("empties when everything is acknowledged", () => {
    const diff = keyedOrder([1, 2], []);
    expect(diff.order).toEqual([]);
    expect(diff.removed).toEqual([1, 2]);
  });
});

describe("foldedLabel", () => {
  it("counts the folded conditions, loaded or not, and says how many of them are critical", () => {
    expect(foldedLabel(2, 0)).toBe("+2 more");
    expect(foldedLabel(1548, 2)).toBe("+1548 more, 2 critical");
  });
});

describe("bannerWorst and summaryLine", () => {
  const none = { raised: 0, raised_critical: 0, cleared_unacknowledged: 0 };

  it("colours the banner by what is raised now, not by the worst severity of cleared conditions", () => {
    const flapped = alarm(1, "critical", "t", { cleared_at: "t2", count: 2638 });
    expect(bannerWorst({ ...none, cleared_unacknowledged: 1 }, [flapped])).toBe("info");
    expect(bannerWorst({ ...none, raised: 1 }, [flapped, alarm(2, "warning", "t")])).toBe("warning");
    expect(bannerWorst({ ...none, raised: 3, raised_critical: 1 }, [])).toBe("critical");
  });

  it("says how many conditions wait for acknowledgement, how many are on now and how many cleared", () => {
    expect(summaryLine(1550, { raised: 3, raised_critical: 1, cleared_unacknowledged: 1547 })).toBe(
      "1550 alarms to acknowledge: 3 on now (1 critical), 1547 cleared",
    );
    expect(summaryLine(1, { ...none, raised: 1 })).toBe("1 alarm to acknowledge: 1 on now");
  });
});

describe("alarmLine", () => {
  it("says how urgent, what, since when, and whether the device reports it cleared", () => {
    const time = (iso: string) => iso.slice(11, 19);
    expect(alarmLine(alarm(1, "critical", "2026-01-01T10:00:00Z"), time)).toBe("Critical — alarm 1 (since 10:00:00)");
    expect(alarmLine(alarm(2, "info", "2026-01-01T10:00:00Z", { cleared_at: "2026-01-01T10:00:05Z", text: " " }), time)).toBe(
      "Note — Unnamed alarm (since 10:00:00; the device reports it cleared)",
    );
    const linkBack = alarm(3, "critical", "2026-01-01T10:00:00Z", { cleared_at: "2026-01-01T10:01:00Z", source: "server" });
    expect(alarmLine(linkBack, time)).toBe("Critical — alarm 3 (since 10:00:00; cleared, the condition is gone)");
  });

  it("gives a condition raised more than once its count, first and last time", () => {
    const time = (iso: string) => iso.slice(11, 19);
    const flapped = alarm(4, "critical", "2026-01-01T10:00:00Z", { count: 37, last_seen_at: "2026-01-01T10:14:59Z", cleared_at: "2026-01-01T10:15:00Z" });
    expect(alarmLine(flapped, time)).toBe("Critical — alarm 4 ×37 (first 10:00:00, last 10:14:59; the device reports it cleared)");
  });
});
