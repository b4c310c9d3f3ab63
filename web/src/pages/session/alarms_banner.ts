/**
 * The alarms banner: the session's unacknowledged alarm conditions in plain words, one line each with how often
 * it was raised ("×37"), severity colours, each with an Acknowledge button (`POST /alarms/{id}/ack`), the true
 * totals from the server (not only the loaded page) and "Acknowledge all N" as one request (`POST /alarms/ack`).
 * Reloaded on live alarm events and on a slow poll; a reload updates the list in place, keyed by alarm id
 * (`keyedOrder`): the item and button of an alarm that stays are the same DOM nodes in the same place, new alarms
 * are appended, acknowledged ones removed.
 */
import { get, post, type Alarm, type Schemas } from "../../api/client";
import { h } from "../../dom";
import { alarmLine, bannerAlarms, bannerWorst, foldedLabel, keyedOrder, severityOf, summaryLine, type AlarmLike, type AlarmTotals } from "../../live/alarms";
import { notice } from "../../ui/layout";

/** Alarms listed before the rest fold under "N more" (the banner must not push the charts off the tablet). */
const SHOWN_FOLDED = 2;
/** Conditions loaded at most (the rest are counted, not listed). */
const LOADED = 50;

type AlarmPage = Schemas["AlarmsPublic"];
type Acknowledged = Schemas["AlarmsAcknowledged"];

const timeText = (iso: string): string => {
  const date = new Date(iso);
  return Number.isNaN(date.getTime()) ? "?" : date.toLocaleTimeString();
};

interface BannerItem {
  element: HTMLElement;
  text: HTMLElement;
  ack: HTMLButtonElement;
  alarm: AlarmLike | null;
}

export class AlarmsBanner {
  readonly element: HTMLElement;
  private readonly list: HTMLElement;
  private readonly message: HTMLElement;
  private readonly summary: HTMLElement;
  private readonly more: HTMLButtonElement;
  private readonly ackAll: HTMLButtonElement;
  /** Conditions the server lists (all pages), and its totals. */
  private total = 0;
  private totals: AlarmTotals = { raised: 0, raised_critical: 0, cleared_unacknowledged: 0 };
  /** The newest condition the server counted at the last load ("Acknowledge all" goes up to it). */
  private newestId: number | null = null;
  /** Listed alarm ids, in list order (`keyedOrder`). */
  private shown: number[] = [];
  private readonly items = new Map<number, BannerItem>();
  /** Alarms whose acknowledgement is on its way (their buttons stay disabled across reloads). */
  private readonly pending = new Set<number>();
  private unfolded = false;
  private loading: Promise<void> | null = null;
  private again = false;

  constructor(
    private readonly sessionId: number,
    private readonly canAcknowledge: () => boolean,
  ) {
    this.list = h("ul", { class: "alarm-list" });
    this.summary = h("p", { class: "alarm-summary", "data-testid": "alarm-summary" });
    this.message = h("div");
    this.more = h("button", { type: "button", class: "alarm-more", hidden: true, "aria-expanded": "false" });
    this.more.addEventListener("click", () => {
      this.unfolded = !this.unfolded;
      this.fold();
    });
    this.ackAll = h("button", { type: "button", class: "ack-all", hidden: true }, "Acknowledge all");
    this.ackAll.addEventListener("click", () => void this.acknowledgeAll());
    this.element = h(
      "section",
      { class: "alarm-banner", "data-testid": "alarm-banner", "data-count": "0", hidden: true, "aria-live": "assertive" },
      this.summary,
      this.list,
      h("div", { class: "alarm-tools" }, this.more, this.ackAll),
      this.message,
    );
  }

  /** Reloads the list (coalesced: at most one request in flight, one more queued). */
  reload(): Promise<void> {
    if (this.loading) {
      this.again = true;
      return this.loading;
    }
    this.loading = (async () => {
      try {
        do {
          this.again = false;
          const query = `session_id=${this.sessionId}&unacknowledged=true&urgent_first=true&limit=${LOADED}`;
          const page = await get<AlarmPage>(`/alarms?${query}`);
          this.total = page.count;
          this.totals = page.totals;
          this.newestId = page.totals.newest_id;
          this.render(bannerAlarms(page.data as (Alarm & AlarmLike)[]));
        } while (this.again);
      } catch (error) {
        this.message.replaceChildren(notice(`Alarms could not be loaded: ${(error as Error).message}`, "error"));
      } finally {
        this.loading = null;
      }
    })();
    return this.loading;
  }

  private render(fresh: (Alarm & AlarmLike)[]): void {
    this.message.replaceChildren();
    const { order, removed } = keyedOrder(this.shown, fresh);
    for (const id of removed) {
      this.items.get(id)?.element.remove();
      this.items.delete(id);
    }
    const canAck = this.canAcknowledge();
    for (const alarm of order) {
      let item = this.items.get(alarm.id);
      if (!item) {
        item = this.item(alarm.id);
        this.items.set(alarm.id, item);
        this.list.append(item.element); // new alarms join at the end: shown ones do not move
      }
      const className = `alarm severity-${severityOf(alarm)}${alarm.cleared_at ? " cleared" : ""}`;
      if (item.element.className !== className) item.element.className = className;
      const line = alarmLine(alarm, timeText);
      if (item.text.textContent !== line) item.text.textContent = line;
      item.ack.disabled = !canAck || this.pending.has(alarm.id);
      item.alarm = alarm;
    }
    this.shown = order.map((a) => a.id);
    const total = Math.max(this.total, order.length);
    if (order.length === 0) this.unfolded = false;
    this.element.hidden = order.length === 0;
    this.ackAll.hidden = total < 2 || !canAck;
    this.ackAll.textContent = `Acknowledge all ${total}`;
    this.element.dataset["count"] = String(total);
    const more = total > order.length ? ` (the ${order.length} most urgent listed)` : "";
    const summary = `${summaryLine(total, this.totals)}${more}`;
    if (this.summary.textContent !== summary) this.summary.textContent = summary;
    const bannerClass = `alarm-banner worst-${bannerWorst(this.totals, order)}`;
    if (this.element.className !== bannerClass) this.element.className = bannerClass;
    this.fold();
  }

  /** One alarm's list item; its text, class and button state are filled in by `render`. */
  private item(id: number): BannerItem {
    const ack = h("button", { type: "button", class: "ack", "data-testid": "ack-alarm" }, "Acknowledge");
    ack.addEventListener("click", () => void this.acknowledge(id, ack));
    const text = h("span", { class: "alarm-text" });
    const element = h("li", { "data-testid": "alarm", "data-alarm-id": String(id) }, text, ack);
    return { element, text, ack, alarm: null };
  }

  private fold(): void {
    let shownCritical = 0;
    this.shown.forEach((id, i) => {
      const item = this.items.get(id)!;
      const hidden = !this.unfolded && i >= SHOWN_FOLDED;
      if (item.element.hidden !== hidden) item.element.hidden = hidden;
      const alarm = item.alarm;
      if (i < SHOWN_FOLDED && alarm && !alarm.cleared_at && severityOf(alarm) === "critical") shownCritical += 1;
    });
    // Behind the fold: every condition the server counts past the first lines, loaded or not.
    const hidden = Math.max(this.total, this.shown.length) - Math.min(SHOWN_FOLDED, this.shown.length);
    this.more.hidden = this.shown.length <= SHOWN_FOLDED;
    this.more.textContent = this.unfolded ? "Show fewer" : foldedLabel(hidden, Math.max(0, this.totals.raised_critical - shownCritical));
    this.more.setAttribute("aria-expanded", String(this.unfolded));
  }

  /** Acknowledges every unacknowledged condition of the session in one request, up to the newest one counted at the
   * last load (one raised meanwhile is not acknowledged unseen). */
  private async acknowledgeAll(): Promise<void> {
    const ids = [...this.shown];
    const maxId = this.newestId ?? Math.max(0, ...ids);
    if (maxId === 0) return;
    this.ackAll.disabled = true;
    for (const id of ids) {
      this.pending.add(id);
      const ack = this.items.get(id)?.ack;
      if (ack) ack.disabled = true;
    }
    let failed: string | null = null;
    try {
      await post<Acknowledged>("/alarms/ack", { session_id: this.sessionId, max_id: maxId });
    } catch (error) {
      failed = (error as Error).message;
    }
    for (const id of ids) this.pending.delete(id);
    this.ackAll.disabled = false;
    await this.reload();
    if (failed) this.message.replaceChildren(notice(`Not acknowledged: ${failed}`, "error"));
  }

  private async acknowledge(id: number, button: HTMLButtonElement): Promise<void> {
    button.disabled = true;
    this.pending.add(id);
    try {
      await post(`/alarms/${id}/ack`);
      this.pending.delete(id);
      await this.reload();
    } catch (error) {
      this.pending.delete(id);
      this.message.replaceChildren(notice(`Acknowledging failed: ${(error as Error).message}`, "error"));
      button.disabled = !this.canAcknowledge();
    }
  }
}
