/**
 * The session header (id, patient, device, state, allowed actions, control, report link), the link chain
 * browser ↔ server ↔ bridge ↔ device, and the STOP button: fixed on screen, any role, no confirm step.
 */
import { ApiError, post, type Session, type User } from "../../api/client";
import { h } from "../../dom";
import type { LinkView } from "../../live/link_chain";

const ACTIONS = [
  { action: "start", label: "Start", testId: "action-start", primary: true },
  { action: "pause", label: "Pause", testId: "action-pause", primary: false },
  { action: "resume", label: "Resume", testId: "action-resume", primary: true },
] as const;

const ACTIVE = new Set(["RUNNING", "PAUSED", "RECOVERED", "HALTED"]);
const WAITING: Record<string, string> = {
  start: "Starting: waiting for the device to walk…",
  pause: "Pausing: waiting for the device to stand…",
  resume: "Resuming: waiting for the device to walk…",
};

export function isActive(session: Session): boolean {
  return ACTIVE.has(session.state);
}

export function canControl(user: User | null): boolean {
  return user !== null && (user.role === "therapist" || user.role === "admin");
}

export class SessionHeader {
  readonly element: HTMLElement;
  private readonly title: HTMLElement;
  private readonly who: HTMLElement;
  private readonly state: HTMLElement;
  private readonly control: HTMLElement;
  private readonly actions: HTMLElement;
  private readonly message: HTMLElement;
  private readonly links: Record<"ws" | "server" | "device", HTMLElement>;

  constructor(
    private readonly sessionId: number,
    private readonly onChanged: (session: Session) => void,
  ) {
    this.title = h("h1", {}, `Session ${sessionId}`);
    this.who = h("span", { class: "session-who muted" }, "…");
    this.state = h("span", { class: "pill state-pill", "data-testid": "session-state" }, "…");
    this.control = h("span", { class: "session-control muted", "data-testid": "session-controller" });
    this.actions = h("div", { class: "session-actions" });
    this.message = h("p", { class: "notice session-message", "data-testid": "action-message", role: "status" });
    const link = (testId: string) => h("span", { class: "link-seg", "data-testid": testId, "data-state": "unknown" }, "");
    this.links = { ws: link("link-ws"), server: link("link-server"), device: link("link-device") };
    const node = (name: string) => h("span", { class: "link-node" }, name);
    this.element = h(
      "header",
      { class: "session-header" },
      h(
        "div",
        { class: "session-title" },
        this.title,
        this.state,
        this.who,
        h("a", { href: `#/sessions/${sessionId}/report`, class: "report-link", "data-testid": "report-link" }, "Report"),
      ),
      h("div", { class: "session-bar" }, this.actions, this.control),
      h(
        "div",
        { class: "link-chain", "aria-label": "Link state: browser, server, bridge, device" },
        node("Browser"),
        this.links.ws,
        node("Server"),
        this.links.server,
        node("Bridge"),
        this.links.device,
        node("Device"),
      ),
      this.message,
    );
  }

  setIdentity(patientCode: string, deviceSerial: string): void {
    this.who.textContent = `Patient ${patientCode} · Device ${deviceSerial}`;
  }

  setLinks(ws: LinkView, server: LinkView, device: LinkView): void {
    for (const [key, view] of [
      ["ws", ws],
      ["server", server],
      ["device", device],
    ] as const) {
      const el = this.links[key];
      if (el.dataset["state"] !== view.state) el.dataset["state"] = view.state;
      const cls = `link-seg ${view.kind}`;
      if (el.className !== cls) el.className = cls;
      if (el.textContent !== view.text) {
        el.textContent = view.text;
        el.title = view.text;
      }
    }
  }

  private sayTimer: number | undefined;
  /** The session state shown now (null until the session is loaded). */
  private shownState: string | null = null;
  /** The state the message under the header describes: it is cleared once the session leaves that state. */
  private messageState: string | null = null;

  /**
   * A line under the header; information fades after a while, errors stay until the next message.
   * `aboutState`: the session state the message describes (an action's outcome): when the session moves to
   * another state, the message no longer holds and is cleared.
   */
  say(text: string, kind: "info" | "error" = "info", aboutState: string | null = null): void {
    window.clearTimeout(this.sayTimer);
    this.messageState = aboutState;
    this.message.textContent = text;
    this.message.className = `notice session-message ${kind}`;
    this.message.setAttribute("role", kind === "error" ? "alert" : "status");
    if (kind === "info") this.sayTimer = window.setTimeout(() => this.clearMessage(), 8000);
  }

  private clearMessage(): void {
    window.clearTimeout(this.sayTimer);
    this.messageState = null;
    this.message.textContent = "";
    this.message.className = "notice session-message";
  }

  destroy(): void {
    window.clearTimeout(this.sayTimer);
  }

  setSession(session: Session, user: User | null): void {
    this.shownState = session.state;
    if (this.messageState !== null && this.messageState !== session.state) this.clearMessage();
    const pendingAction = session.pending_action ?? null;
    this.state.textContent = pendingAction === null ? session.state : `${session.state} → ${pendingAction.toUpperCase()}…`;
    this.state.className = `pill state-pill state-${session.state.toLowerCase()}${pendingAction === null ? "" : " pending"}`;
    this.state.title = session.device_halt_text ?? "";
    if (pendingAction !== null) this.say(WAITING[pendingAction] ?? "Waiting for the device…", "info", session.state);
    else if (session.state === "HALTED") this.say(session.device_halt_text ?? "The device stopped walking by itself.", "error", "HALTED");
    const mine = user !== null && session.controller_id === user.id;
    this.control.textContent = !isActive(session)
      ? session.state === "CREATED"
        ? "Starting makes you the therapist in control"
        : ""
      : session.controller_id === null
        ? "No therapist in control"
        : mine
          ? "You are in control"
          : `In control: ${session.controller_name ?? `user #${session.controller_id}`}`;
    const buttons: HTMLElement[] = [];
    if (canControl(user)) {
      for (const spec of ACTIONS) {
        if (!session.allowed_actions.includes(spec.action)) continue;
        const needsControl = spec.action !== "start" && !mine;
        const button = h(
          "button",
          {
            type: "button",
            class: spec.primary ? "primary" : undefined,
            "data-testid": spec.testId,
            disabled: needsControl,
            title: needsControl ? "Take control first" : undefined,
          },
          spec.label,
        );
        button.addEventListener("click", () => void this.act(spec.action, spec.label, button));
        buttons.push(button);
      }
      if (isActive(session) && !mine) {
        const take = h("button", { type: "button", "data-testid": "action-take-control" }, "Take control");
        take.addEventListener("click", () => void this.act("take-control", "Take control", take));
        buttons.push(take);
      }
    }
    this.actions.replaceChildren(...buttons);
  }

  private async act(action: string, label: string, button: HTMLButtonElement): Promise<void> {
    button.disabled = true;
    try {
      const session = await post<Session>(`/sessions/${this.sessionId}/${action}`);
      const waiting = session.pending_action ? WAITING[session.pending_action] : undefined;
      this.say(waiting ?? `${label}: done, the session is ${session.state}.`, "info", session.state);
      this.onChanged(session);
    } catch (error) {
      this.say(`${label} refused: ${(error as Error).message}`, "error", this.shownState);
      button.disabled = false;
    }
  }
}

/** A successful STOP's note stays this long (ms); a failure stays until the next press. */
const STOP_NOTE_MS = 20_000;

/** STOP: always on screen (fixed), any role, no confirm; says what happened. */
export function stopControl(sessionId: number, onStopped: (session: Session) => void): HTMLElement {
  const result = h("p", { class: "stop-result", "data-testid": "stop-result", role: "status", "aria-live": "assertive" });
  const button = h("button", { type: "button", class: "stop-button", "data-testid": "stop", "aria-label": "STOP the session" }, "STOP");
  let inFlight = 0;
  let fade: number | undefined;
  // Every press sends (STOP is idempotent): a request stuck on a bad network never blocks the next press.
  button.addEventListener("click", async () => {
    inFlight++;
    button.classList.add("busy");
    window.clearTimeout(fade);
    result.className = "stop-result";
    result.textContent = "Stopping…";
    try {
      const session = await post<Session>(`/sessions/${sessionId}/stop`);
      result.textContent = `Stopped ${new Date().toLocaleTimeString()} — session ${session.state}`;
      result.classList.add("ok");
      // the state pill keeps saying STOPPED; the note stops covering the screen after a while
      window.clearTimeout(fade);
      fade = window.setTimeout(() => {
        if (result.classList.contains("ok")) result.textContent = "";
      }, STOP_NOTE_MS);
      onStopped(session);
    } catch (error) {
      const text = error instanceof ApiError && error.status === 0 ? "the server cannot be reached" : (error as Error).message;
      result.textContent = `STOP FAILED: ${text}. Press again, or use the device's own stop.`;
      result.classList.add("bad");
    } finally {
      if (--inFlight === 0) button.classList.remove("busy");
    }
  });
  return h("div", { class: "stop-dock" }, result, button);
}
