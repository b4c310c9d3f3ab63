/**
 * Settings: set vs applied assistance per leg and gait speed, inputs bounded by the prescription, a confirm
 * step (old → new) before `PUT /sessions/{id}/settings`, pending until the device reports it applied, and the
 * server's refusal shown as it names the field and bound.
 */
import { ApiError, put, type Patient, type Session, type SettingChange } from "../../api/client";
import { h } from "../../dom";
import {
  confirmSummary,
  FIELD_LABEL,
  FIELD_STEP,
  FIELD_UNIT,
  formatSetting,
  parseSettings,
  prescriptionBounds,
  settingsDiff,
  settingsOf,
  type Bounds,
  type SettingField,
  type Settings,
} from "../../live/settings";

/** "0–100 %", "2.0–4.5 km/h". */
function boundsText(field: SettingField, min: number, max: number): string {
  const unit = FIELD_UNIT[field];
  return field === "gait_speed_km_h" ? `${min.toFixed(1)}–${max.toFixed(1)} ${unit}` : `${Math.round(min)}–${Math.round(max)} ${unit}`;
}

const ORDER: SettingField[] = ["assistance_right_pct", "assistance_left_pct", "gait_speed_km_h"];
const TEST_ID: Record<SettingField, string> = {
  assistance_left_pct: "assist-left",
  assistance_right_pct: "assist-right",
  gait_speed_km_h: "speed",
};
const SHORT: Record<SettingField, string> = {
  assistance_left_pct: "applied-assist-left",
  assistance_right_pct: "applied-assist-right",
  gait_speed_km_h: "applied-speed",
};
const REQUESTED: Record<SettingField, string> = {
  assistance_left_pct: "requested-assist-left",
  assistance_right_pct: "requested-assist-right",
  gait_speed_km_h: "requested-speed",
};

interface FieldRow {
  number: HTMLInputElement;
  slider: HTMLInputElement;
  requested: HTMLElement;
  applied: HTMLElement;
  bounds: HTMLElement;
}

export interface SettingsContext {
  /** Whether this user may change settings now, and if not, why. */
  editable(): { ok: boolean; why: string };
  /** Called after a change was accepted (the page refreshes the session). */
  changed(change: SettingChange): void;
}

export class SettingsPanel {
  readonly element: HTMLElement;
  private readonly rows = new Map<SettingField, FieldRow>();
  private readonly error: HTMLElement;
  private readonly status: HTMLElement;
  private readonly hint: HTMLElement;
  private readonly apply: HTMLButtonElement;
  private readonly confirm: HTMLElement;
  private bounds: Bounds | null = null;
  private session: Session | null = null;
  private edited = false;
  private sending = false;

  constructor(private readonly context: SettingsContext) {
    this.error = h("p", { class: "notice error settings-error", "data-testid": "settings-error", role: "alert", hidden: true });
    this.status = h("p", { class: "settings-status", "data-testid": "settings-status", role: "status", tabindex: "-1" });
    this.hint = h("p", { class: "muted settings-hint" });
    this.apply = h("button", { type: "button", class: "primary", "data-testid": "apply-settings" }, "Apply…");
    this.apply.addEventListener("click", () => this.openConfirm());
    this.confirm = h("div", { class: "settings-confirm", hidden: true, role: "dialog", "aria-label": "Confirm the new settings" });
    const rows = ORDER.map((field) => this.fieldRow(field));
    this.element = h(
      "section",
      { class: "card settings-panel", "data-testid": "settings" },
      h("h2", {}, "Settings"),
      rows,
      h("div", { class: "settings-actions" }, this.apply, this.status),
      this.hint,
      this.error,
      this.confirm,
    );
    this.element.addEventListener("keydown", (event) => {
      if (event.key !== "Escape" || this.confirm.hidden) return;
      event.preventDefault();
      this.hideConfirm();
      this.apply.focus();
    });
  }

  private fieldRow(field: SettingField): HTMLElement {
    const step = String(FIELD_STEP[field]);
    const number = h("input", {
      type: "number",
      step,
      inputmode: "decimal",
      "data-testid": `${TEST_ID[field]}-input`,
      "aria-label": `${FIELD_LABEL[field]} (${FIELD_UNIT[field]})`,
    });
    const slider = h("input", { type: "range", step, "aria-label": `${FIELD_LABEL[field]} slider`, tabindex: "-1" });
    slider.addEventListener("input", () => {
      number.value = slider.value;
      this.touched(field);
    });
    number.addEventListener("input", () => {
      if (number.value !== "" && Number.isFinite(Number(number.value))) slider.value = number.value;
      this.touched(field);
    });
    const requested = h("span", { class: "num setting-requested", "data-testid": REQUESTED[field] }, "—");
    const applied = h("span", { class: "num setting-applied", "data-testid": SHORT[field] }, "—");
    const bounds = h("span", { class: "muted setting-bounds" });
    this.rows.set(field, { number, slider, requested, applied, bounds });
    return h(
      "div",
      { class: "setting-row" },
      h(
        "div",
        { class: "setting-line" },
        h("span", { class: "setting-label" }, FIELD_LABEL[field]),
        bounds,
        h("span", { class: "setting-values" }, "set ", requested, " · applied ", applied),
      ),
      h("div", { class: "setting-inputs" }, slider, number),
    );
  }

  private touched(field: SettingField): void {
    this.edited = true;
    this.rows.get(field)!.number.removeAttribute("aria-invalid");
    this.hideConfirm();
  }

  setPatient(patient: Patient): void {
    this.bounds = prescriptionBounds(patient);
    for (const [field, row] of this.rows) {
      const { min, max } = this.bounds[field];
      for (const input of [row.number, row.slider]) {
        input.min = String(min);
        input.max = String(max);
      }
      row.bounds.textContent = boundsText(field, min, max);
      row.bounds.title = `prescribed for this patient: ${boundsText(field, min, max)}`;
    }
    if (this.session) this.setSession(this.session, null);
  }

  /** Shows the session's requested/applied values and whether its latest change is still pending. */
  setSession(session: Session, latest: SettingChange | null): void {
    this.session = session;
    const requested = settingsOf(session.requested);
    const applied = settingsOf(session.applied);
    for (const [field, row] of this.rows) {
      row.requested.textContent = formatSetting(field, requested?.[field]);
      row.applied.textContent = formatSetting(field, applied?.[field]);
      if (!this.edited && requested) {
        row.number.value = String(requested[field]);
        row.slider.value = String(requested[field]);
      }
    }
    const pending = latest?.state === "PENDING";
    const refused = latest !== null && (latest.state === "FAILED" || latest.state === "EXPIRED");
    this.element.dataset["pending"] = pending ? "true" : "false";
    this.status.textContent = settingsStatus(session, latest, applied !== null);
    this.status.className = `settings-status ${pending && session.state !== "CREATED" ? "pending" : ""}${refused ? " error" : ""}`;
    this.refreshEditable();
  }

  /** Enables the inputs only for the controlling therapist of a running or paused session. */
  refreshEditable(): void {
    const { ok, why } = this.context.editable();
    for (const row of this.rows.values()) {
      row.number.disabled = !ok;
      row.slider.disabled = !ok;
    }
    this.apply.disabled = !ok || this.sending;
    this.hint.textContent = ok ? "" : why;
    this.hint.hidden = ok;
    if (!ok) this.hideConfirm();
  }

  private showError(text: string): void {
    this.error.textContent = text;
    this.error.hidden = text === "";
  }

  private hideConfirm(): void {
    this.confirm.hidden = true;
    this.confirm.replaceChildren();
  }

  private texts(): Record<SettingField, string> {
    const texts = {} as Record<SettingField, string>;
    for (const [field, row] of this.rows) texts[field] = row.number.value;
    return texts;
  }

  private openConfirm(): void {
    if (!this.bounds || !this.session) return;
    this.showError("");
    const { values, problems } = parseSettings(this.texts(), this.bounds);
    for (const [field, row] of this.rows) {
      if (problems.some((p) => p.field === field)) row.number.setAttribute("aria-invalid", "true");
      else row.number.removeAttribute("aria-invalid");
    }
    if (!values) {
      this.showError(problems.map((p) => p.message).join("; "));
      return;
    }
    const old = settingsOf(this.session.requested)!;
    const lines = confirmSummary(settingsDiff(old, values));
    const send = h("button", { type: "button", class: "primary", "data-testid": "confirm-settings", disabled: lines.length === 0 }, "Confirm and send");
    const cancel = h("button", { type: "button", "data-testid": "cancel-settings" }, "Cancel");
    send.addEventListener("click", () => void this.send(values, send));
    cancel.addEventListener("click", () => {
      this.hideConfirm();
      this.apply.focus();
    });
    this.confirm.replaceChildren(
      h("h3", {}, lines.length ? "Send these changes to the device?" : "Nothing changes"),
      h("ul", { class: "confirm-lines", "data-testid": "confirm-summary" }, lines.map((line) => h("li", {}, line))),
      h("div", { class: "row" }, send, cancel),
    );
    this.confirm.hidden = false;
    (lines.length ? send : cancel).focus();
  }

  private async send(values: Settings, button: HTMLButtonElement): Promise<void> {
    if (!this.session) return;
    this.sending = true;
    button.disabled = true;
    this.apply.disabled = true;
    try {
      const change = await put<SettingChange>(`/sessions/${this.session.id}/settings`, values);
      this.hideConfirm();
      this.edited = false;
      this.showError("");
      this.status.textContent = "Pending: waiting for the device to apply…";
      this.context.changed(change);
    } catch (error) {
      const fields = error instanceof ApiError ? error.fields : [];
      for (const f of fields) this.rows.get(f.field as SettingField)?.number.setAttribute("aria-invalid", "true");
      this.showError((error as Error).message);
      this.hideConfirm();
    } finally {
      this.sending = false;
      this.refreshEditable();
    }
    // the pressed button went with the confirm box: focus Apply again, or the status saying what happens
    if (this.apply.disabled) this.status.focus();
    else this.apply.focus();
  }
}

/** The settings panel's status line in words: pending, ramping (with the values), applied, or why not. */
export function settingsStatus(session: Session, latest: SettingChange | null, hasApplied: boolean): string {
  if (session.state === "CREATED") return "Sent to the device when the session starts";
  if (latest !== null && latest.state === "PENDING") {
    const got = latest.applied;
    if (got !== null && got !== undefined) {
      const want = latest.requested;
      return (
        `Ramping: left ${got.assistance_left_pct.toFixed(0)} → ${want.assistance_left_pct.toFixed(0)} %, ` +
        `right ${got.assistance_right_pct.toFixed(0)} → ${want.assistance_right_pct.toFixed(0)} %, ` +
        `${got.gait_speed_km_h.toFixed(1)} → ${want.gait_speed_km_h.toFixed(1)} km/h`
      );
    }
    return "Pending: waiting for the device to apply…";
  }
  if (latest !== null && latest.state === "EXPIRED") return `Not applied: ${latest.error ?? "it did not reach the device in time"}`;
  if (latest !== null && latest.state === "FAILED") return `Not applied: ${latest.error ?? "the device refused it"}`;
  if (hasApplied) return session.applied_at ? `Applied ${new Date(session.applied_at).toLocaleTimeString()}` : "Applied";
  return "Not applied by the device yet";
}
