import { describe, expect, it } from "vitest";
import type { Alarm } from "../../api/client";
import { alarmsSection, episodeText } from "./alarms";

const condition = (id: number, count: number, extra: Partial<Alarm> = {}): Alarm => ({
  id,
  source: "device",
  device_id: 1,
  session_id: 1,
  code: 0x8130,
  node: 2,
  bus: "right",
  text: `condition ${id}`,
  severity: "critical",
  state: "cleared",
  count,
  raised_at: "2026-01-01T10:00:00Z",
  last_seen_at: "2026-01-01T10:14:59Z",
  acknowledged_by_id: null,
  acknowledged_at: null,
  cleared_at: "2026-01-01T10:15:00Z",
  ...extra,
});

describe("alarmsSection", () => {
  it("lists each condition once with how often it was raised, and its episodes behind a disclosure", () => {
    const flapped = 2638;
    const section = alarmsSection([condition(1, flapped), condition(2, 1, { cleared_at: null, state: "active" })], 2);
    const rows = [...section.querySelectorAll("tbody tr")];
    expect(rows.map((row) => row.getAttribute("data-alarm-id"))).toEqual(["1", "2"]);
    const details = rows[0]!.querySelectorAll("[data-testid=alarm-episodes]");
    expect(details).toHaveLength(1);
    expect(details[0]!.querySelector("summary")?.textContent).toBe(`×${flapped}`);
    expect(rows[1]!.querySelector("[data-testid=alarm-episodes]")).toBeNull();
    expect(rows[1]!.textContent).toContain("raised now");
  });
});

describe("episodeText", () => {
  it("says when an episode was raised and whether it cleared", () => {
    expect(episodeText({ raised_at: "2026-01-01T10:00:00Z", cleared_at: null })).toMatch(/^raised .+, not cleared$/);
    expect(episodeText({ raised_at: "2026-01-01T10:00:00Z", cleared_at: "2026-01-01T10:00:04Z" })).toMatch(/^raised .+, cleared .+$/);
  });
});
