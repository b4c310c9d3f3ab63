import { describe, expect, it } from "vitest";
import { alarmLine, bannerAlarms } from "./alarms";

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
});

describe("alarmLine", () => {
  it("says how urgent, what, since when, and whether the device reports it cleared", () => {
    const time = (iso: string) => iso.slice(11, 19);
    expect(alarmLine(alarm(1, "critical", "2026-01-01T10:00:00Z"), time)).toBe("Critical — alarm 1 (since 10:00:00)");
    expect(alarmLine(alarm(2, "info", "2026-01-01T10:00:00Z", { cleared_at: "2026-01-01T10:00:05Z", text: " " }), time)).toBe(
      "Note — Unnamed alarm (since 10:00:00; the device reports it cleared)",
    );
  });
});
