/**
 * The alarms banner's content: the session's unacknowledged alarm conditions (one per source, node and code, with
 * how often it was raised), raised ones before cleared ones, most severe then most recently seen first on the first
 * load, then in a stable order (`keyedOrder`: shown alarms keep their places, new ones join at the end), each in
 * plain words (what, how urgent, how often, since when, whether it is reported gone).
 *
 * A condition's severity is the worst it was raised with; a cleared one keeps that word but is shown muted and does
 * not colour the banner: a heartbeat that flapped and is gone is not a critical alarm on now.
 */
import { counted } from "./plural";

export type Severity = "critical" | "warning" | "info";

export interface AlarmLike {
  id: number;
  severity: string;
  text: string;
  raised_at: string;
  source?: string;
  acknowledged_at?: string | null;
  /** When the condition was reported gone: by the device, or by the server for its own (newer servers). */
  cleared_at?: string | null;
  /** Episodes (raises) of the condition. */
  count?: number;
  /** When it was last raised or reported on. */
  last_seen_at?: string;
}

/** Totals over every listed condition, not only the loaded page (`AlarmTotalsPublic`). */
export interface AlarmTotals {
  raised: number;
  raised_critical: number;
  cleared_unacknowledged: number;
  newest_id?: number | null;
}

const RANK: Record<string, number> = { critical: 0, warning: 1, info: 2 };

export const SEVERITY_WORD: Record<Severity, string> = {
  critical: "Critical",
  warning: "Warning",
  info: "Note",
};

export function severityOf(alarm: AlarmLike): Severity {
  return alarm.severity === "critical" || alarm.severity === "warning" ? alarm.severity : "info";
}

const seenAt = (a: AlarmLike): number => Date.parse(a.last_seen_at ?? a.raised_at);

/** The alarms to show: unacknowledged only, raised before cleared, critical first, then most recently seen first. */
export function bannerAlarms<T extends AlarmLike>(alarms: readonly T[]): T[] {
  return alarms
    .filter((a) => !a.acknowledged_at)
    .sort((a, b) => {
      const byRaised = Number(Boolean(a.cleared_at)) - Number(Boolean(b.cleared_at));
      if (byRaised !== 0) return byRaised;
      const bySeverity = (RANK[severityOf(a)] ?? 2) - (RANK[severityOf(b)] ?? 2);
      return bySeverity !== 0 ? bySeverity : seenAt(b) - seenAt(a);
    });
}

/**
 * One condition as a line: "Critical — <text> (since 14:03:12)", or with its count "Critical — <text> ×37 (first
 * 14:03:12, last 14:17:40; the device reports it cleared)".
 */
export function alarmLine(alarm: AlarmLike, timeText: (iso: string) => string): string {
  const text = alarm.text.trim() || "Unnamed alarm";
  const count = alarm.count ?? 1;
  const when =
    count > 1 && alarm.last_seen_at
      ? `first ${timeText(alarm.raised_at)}, last ${timeText(alarm.last_seen_at)}`
      : `since ${timeText(alarm.raised_at)}`;
  // The server clears its own alarm (the device link silent) when the link is back.
  const reporter = alarm.source === "server" ? "; cleared, the condition is gone" : "; the device reports it cleared";
  const cleared = alarm.cleared_at ? reporter : "";
  const times = count > 1 ? ` ×${count}` : "";
  return `${SEVERITY_WORD[severityOf(alarm)]} — ${text}${times} (${when}${cleared})`;
}

/** The banner's colour: the worst severity among the conditions raised now (cleared ones do not count). */
export function bannerWorst(totals: AlarmTotals, listed: readonly AlarmLike[]): Severity {
  if (totals.raised_critical > 0) return "critical";
  return listed.some((a) => !a.cleared_at && severityOf(a) === "warning") || totals.raised > 0 ? "warning" : "info";
}

/** What the banner holds in words: "3 alarms to acknowledge: 1 on now (1 critical), 2 cleared". */
export function summaryLine(count: number, totals: AlarmTotals): string {
  const parts: string[] = [];
  if (totals.raised > 0) parts.push(`${totals.raised} on now${totals.raised_critical > 0 ? ` (${totals.raised_critical} critical)` : ""}`);
  if (totals.cleared_unacknowledged > 0) parts.push(`${totals.cleared_unacknowledged} cleared`);
  return `${counted(count, "alarm")} to acknowledge${parts.length ? `: ${parts.join(", ")}` : ""}`;
}

/**
 * The banner's order after a reload, keyed by alarm id: the alarms already listed keep their places (minus
 * those gone: acknowledged, or no longer listed by the server), the new ones come after them in `fresh`'s
 * order. So a shown alarm never moves down and never folds behind "+N more" because of a reload; a new
 * one joins at the end.
 */
export interface KeyedOrder<T> {
  /** What to list, in order. */
  order: T[];
  /** Ids new in this reload (their items are created). */
  added: number[];
  /** Ids listed before and gone now (their items are removed). */
  removed: number[];
}

export function keyedOrder<T extends { id: number }>(previous: readonly number[], fresh: readonly T[]): KeyedOrder<T> {
  const byId = new Map<number, T>();
  for (const alarm of fresh) if (!byId.has(alarm.id)) byId.set(alarm.id, alarm);
  const order: T[] = [];
  const removed: number[] = [];
  const kept = new Set<number>();
  for (const id of previous) {
    const alarm = byId.get(id);
    if (alarm === undefined || kept.has(id)) {
      if (alarm === undefined) removed.push(id);
      continue;
    }
    kept.add(id);
    order.push(alarm);
  }
  const added: number[] = [];
  for (const alarm of byId.values()) {
    if (kept.has(alarm.id)) continue;
    added.push(alarm.id);
    order.push(alarm);
  }
  return { order, added, removed };
}

/** The fold button's words for the conditions behind it (loaded or not): "+3 more", "+3 more, 1 critical". */
export function foldedLabel(hidden: number, hiddenCritical: number): string {
  return hiddenCritical > 0 ? `+${hidden} more, ${hiddenCritical} critical` : `+${hidden} more`;
}
