/**
 * The alarms banner: the session's unacknowledged alarms in plain words, severity colours, each with an
 * Acknowledge button (`POST /alarms/{id}/ack`). Reloaded on live alarm events and on a slow poll.
 */
import { get, post, type Alarm } from "../../api/client";
import { h, replaceChildren } from "../../dom";
import { alarmLine, bannerAlarms, severityOf, type AlarmLike } from "../../live/alarms";
import { notice } from "../../ui/layout";

/** Alarms listed before the rest fold under "N more" (the banner must not push the charts off the tablet). */
const SHOWN_FOLDED = 2;

const timeText = (iso: string): string => {
  const date = new Date(iso);
  return Number.isNaN(date.getTime()) ? "?" : date.toLocaleTimeString();
};

export class AlarmsBanner {
  readonly element: HTMLElement;
  private readonly list: HTMLElement;
  private readonly message: HTMLElement;
  private readonly more: HTMLButtonElement;
  private readonly ackAll: HTMLButtonElement;
  private shown: number[] = [];
  private unfolded = false;
  private loading: Promise<void> | null = null;
  private again = false;

  constructor(
    private readonly sessionId: number,
    private readonly canAcknowledge: () => boolean,
  ) {
    this.list = h("ul", { class: "alarm-list" });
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
          const page = await get<{ data: Alarm[] }>(`/alarms?session_id=${this.sessionId}&unacknowledged=true&limit=50`);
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

  private render(alarms: (Alarm & AlarmLike)[]): void {
    this.message.replaceChildren();
    this.element.hidden = alarms.length === 0;
    this.shown = alarms.map((a) => a.id);
    this.ackAll.hidden = alarms.length < 2 || !this.canAcknowledge();
    this.ackAll.textContent = `Acknowledge all ${alarms.length}`;
    this.element.dataset["count"] = String(alarms.length);
    const worst = alarms[0] ? severityOf(alarms[0]) : "info";
    this.element.className = `alarm-banner worst-${worst}`;
    replaceChildren(
      this.list,
      alarms.map((alarm) => {
        const severity = severityOf(alarm);
        const ack = h(
          "button",
          { type: "button", class: "ack", "data-testid": "ack-alarm", disabled: !this.canAcknowledge() },
          "Acknowledge",
        );
        ack.addEventListener("click", () => void this.acknowledge(alarm.id, ack));
        return h(
          "li",
          { class: `alarm severity-${severity}${alarm.cleared_at ? " cleared" : ""}`, "data-testid": "alarm", "data-alarm-id": String(alarm.id) },
          h("span", { class: "alarm-text" }, alarmLine(alarm, timeText)),
          ack,
        );
      }),
    );
    this.fold();
  }

  private fold(): void {
    const items = Array.from(this.list.children) as HTMLElement[];
    items.forEach((item, i) => (item.hidden = !this.unfolded && i >= SHOWN_FOLDED));
    const folded = items.length - SHOWN_FOLDED;
    this.more.hidden = folded <= 0;
    this.more.textContent = this.unfolded ? "Show fewer" : `+${folded} more`;
    this.more.setAttribute("aria-expanded", String(this.unfolded));
  }

  private async acknowledgeAll(): Promise<void> {
    this.ackAll.disabled = true;
    const failed: string[] = [];
    for (const id of this.shown) {
      try {
        await post(`/alarms/${id}/ack`);
      } catch (error) {
        failed.push(`#${id}: ${(error as Error).message}`);
      }
    }
    this.ackAll.disabled = false;
    await this.reload();
    if (failed.length) this.message.replaceChildren(notice(`Not acknowledged: ${failed.join("; ")}`, "error"));
  }

  private async acknowledge(id: number, button: HTMLButtonElement): Promise<void> {
    button.disabled = true;
    try {
      await post(`/alarms/${id}/ack`);
      await this.reload();
    } catch (error) {
      this.message.replaceChildren(notice(`Acknowledging failed: ${(error as Error).message}`, "error"));
      button.disabled = false;
    }
  }
}
