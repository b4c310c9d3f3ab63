/**
 * The session's alarm conditions, newest first (as the server lists them): each once, with how often it was raised,
 * first and last time, its worst severity and its state; its episodes (each raise and clear) load when opened.
 */
import { get, type Alarm, type Schemas } from "../../api/client";
import { h } from "../../dom";
import { localTime } from "../../ui/format";

const SEVERITY_KIND: Record<string, string> = { critical: "bad", warning: "warn", info: "" };
/** Episodes listed when a condition is opened (the rest are counted). */
const EPISODES_SHOWN = 100;

type Episodes = Schemas["AlarmEpisodesPublic"];

/** "0xFF10" for an alarm code. */
export const alarmCode = (code: number): string => `0x${code.toString(16).toUpperCase().padStart(4, "0")}`;

/** Who acknowledged and whether the device reports the condition gone, in words. */
export function alarmStatus(alarm: Alarm): string {
  const parts: string[] = [];
  parts.push(alarm.acknowledged_at ? `acknowledged ${localTime(alarm.acknowledged_at)}` : "not acknowledged");
  parts.push(alarm.cleared_at ? `cleared ${localTime(alarm.cleared_at)}` : "raised now");
  return parts.join("; ");
}

/** One episode in words: "raised 10:00:00, cleared 10:00:04" (or "not cleared"). */
export function episodeText(episode: { raised_at: string; cleared_at: string | null }): string {
  return `raised ${localTime(episode.raised_at)}, ${episode.cleared_at ? `cleared ${localTime(episode.cleared_at)}` : "not cleared"}`;
}

/** The condition's count; for more than one, a disclosure that loads its episodes when first opened. */
function countCell(alarm: Alarm): HTMLElement {
  if (alarm.count <= 1) return h("td", { class: "num" }, "1");
  const list = h("ol", { class: "episodes" });
  const details = h("details", { "data-testid": "alarm-episodes" }, h("summary", {}, `×${alarm.count}`), list);
  let loaded = false;
  details.addEventListener("toggle", () => {
    if (!details.open || loaded) return;
    loaded = true;
    get<Episodes>(`/alarms/${alarm.id}/episodes?limit=${EPISODES_SHOWN}`).then(
      (page) => {
        list.replaceChildren(...page.data.map((episode) => h("li", {}, episodeText(episode))));
        if (page.count > page.data.length) list.after(h("p", { class: "muted" }, `The first ${page.data.length} of ${page.count} episodes.`));
      },
      (error: Error) => {
        loaded = false;
        list.replaceChildren(h("li", {}, `Episodes could not be loaded: ${error.message}`));
      },
    );
  });
  return h("td", { class: "num" }, details);
}

export function alarmsSection(alarms: Alarm[], total: number): HTMLElement {
  const rows = alarms.map((alarm) =>
    h(
      "tr",
      { dataset: { alarmId: String(alarm.id) } },
      h("td", {}, localTime(alarm.raised_at)),
      h("td", {}, alarm.count > 1 ? localTime(alarm.last_seen_at) : "—"),
      h("td", {}, h("span", { class: `pill ${SEVERITY_KIND[alarm.severity] ?? ""}` }, alarm.severity)),
      h("td", {}, alarm.text),
      countCell(alarm),
      h("td", { class: "num" }, alarmCode(alarm.code)),
      h("td", {}, alarm.source),
      h("td", {}, alarmStatus(alarm)),
    ),
  );
  const heads = ["First raised", "Last raised", "Worst severity", "Alarm", "Times", "Code", "Source", "Status"];
  return h(
    "section",
    { class: "card", "data-testid": "report-alarms" },
    h("h2", {}, `Alarms (${total})`),
    rows.length
      ? h("table", { class: "list" }, h("thead", {}, h("tr", {}, heads.map((t) => h("th", {}, t)))), h("tbody", {}, rows))
      : h("p", { class: "muted" }, "No alarms during this session."),
    total > alarms.length ? h("p", { class: "muted" }, `Showing the newest ${alarms.length} of ${total}.`) : null,
  );
}
