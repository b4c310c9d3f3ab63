/** The session's alarms with time and text, newest first (as the server lists them). */
import type { Alarm } from "../../api/client";
import { h } from "../../dom";
import { localTime } from "../../ui/format";

const SEVERITY_KIND: Record<string, string> = { critical: "bad", warning: "warn", info: "" };

/** "0xFF10" for an alarm code. */
export const alarmCode = (code: number): string => `0x${code.toString(16).toUpperCase().padStart(4, "0")}`;

/** Who acknowledged and whether the device reports the condition gone, in words. */
export function alarmStatus(alarm: Alarm): string {
  const parts: string[] = [];
  parts.push(alarm.acknowledged_at ? `acknowledged ${localTime(alarm.acknowledged_at)}` : "not acknowledged");
  if (alarm.cleared_at) parts.push(`cleared ${localTime(alarm.cleared_at)}`);
  return parts.join("; ");
}

export function alarmsSection(alarms: Alarm[], total: number): HTMLElement {
  const rows = alarms.map((alarm) =>
    h(
      "tr",
      { dataset: { alarmId: String(alarm.id) } },
      h("td", {}, localTime(alarm.raised_at)),
      h("td", {}, h("span", { class: `pill ${SEVERITY_KIND[alarm.severity] ?? ""}` }, alarm.severity)),
      h("td", {}, alarm.text),
      h("td", { class: "num" }, alarmCode(alarm.code)),
      h("td", {}, alarm.source),
      h("td", {}, alarmStatus(alarm)),
    ),
  );
  return h(
    "section",
    { class: "card", "data-testid": "report-alarms" },
    h("h2", {}, `Alarms (${total})`),
    rows.length
      ? h("table", { class: "list" }, h("thead", {}, h("tr", {}, ["Raised", "Severity", "Alarm", "Code", "Source", "Status"].map((t) => h("th", {}, t)))), h("tbody", {}, rows))
      : h("p", { class: "muted" }, "No alarms during this session."),
    total > alarms.length ? h("p", { class: "muted" }, `Showing the newest ${alarms.length} of ${total}.`) : null,
  );
}
