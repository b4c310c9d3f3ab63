/**
 * The alarms banner's content: unacknowledged alarms of the session, most severe then newest first, each in
 * plain words (what, how urgent, since when, whether the device reports it gone).
 */

export type Severity = "critical" | "warning" | "info";

export interface AlarmLike {
  id: number;
  severity: string;
  text: string;
  raised_at: string;
  source?: string;
  acknowledged_at?: string | null;
  /** Device alarms: when the device reported the condition gone (newer servers). */
  cleared_at?: string | null;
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

/** The alarms to show: unacknowledged only, critical first, then newest first. */
export function bannerAlarms<T extends AlarmLike>(alarms: readonly T[]): T[] {
  return alarms
    .filter((a) => !a.acknowledged_at)
    .sort((a, b) => {
      const bySeverity = (RANK[severityOf(a)] ?? 2) - (RANK[severityOf(b)] ?? 2);
      return bySeverity !== 0 ? bySeverity : Date.parse(b.raised_at) - Date.parse(a.raised_at);
    });
}

/** One alarm as a line: "Critical — <text> (since 14:03:12; the device reports it cleared)". */
export function alarmLine(alarm: AlarmLike, timeText: (iso: string) => string): string {
  const text = alarm.text.trim() || "Unnamed alarm";
  const since = timeText(alarm.raised_at);
  const cleared = alarm.cleared_at ? "; the device reports it cleared" : "";
  return `${SEVERITY_WORD[severityOf(alarm)]} — ${text} (since ${since}${cleared})`;
}
