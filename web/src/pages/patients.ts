/**
 * Patients: the list, a new patient, the prescription (bounds on assistance per leg and on gait speed, inside
 * the device-wide hard bounds the server enforces), and starting a session for a patient on a device.
 */
import { ApiError, get, patch, post, type Device, type Patient, type PatientCreate, type Session } from "../api/client";
import { h, replaceChildren } from "../dom";
import { localTime, percent } from "../ui/format";
import { notice } from "../ui/layout";
import { navigate } from "../router";

type Field = { name: keyof PatientCreate; label: string; unit: string; step: string; percent?: boolean };

const BODY_FIELDS: Field[] = [
  { name: "body_mass_kg", label: "Body mass", unit: "kg", step: "0.1" },
  { name: "height_m", label: "Height", unit: "m", step: "0.01" },
  { name: "stride_length_m", label: "Stride length (blank: from height)", unit: "m", step: "0.01" },
];

const PRESCRIPTION_FIELDS: Field[] = [
  { name: "assistance_left_min", label: "Left assistance min", unit: "%", step: "1", percent: true },
  { name: "assistance_left_max", label: "Left assistance max", unit: "%", step: "1", percent: true },
  { name: "assistance_right_min", label: "Right assistance min", unit: "%", step: "1", percent: true },
  { name: "assistance_right_max", label: "Right assistance max", unit: "%", step: "1", percent: true },
  { name: "gait_speed_min_km_h", label: "Gait speed min", unit: "km/h", step: "0.1" },
  { name: "gait_speed_max_km_h", label: "Gait speed max", unit: "km/h", step: "0.1" },
];

/** The form's values as the API's body: percents to fractions, blanks left out. */
export function patientBody(values: Record<string, string>): Record<string, unknown> {
  const body: Record<string, unknown> = {};
  for (const field of [...BODY_FIELDS, ...PRESCRIPTION_FIELDS]) {
    const raw = (values[field.name] ?? "").trim();
    if (raw === "") continue;
    const number = Number(raw);
    body[field.name] = field.percent ? number / 100 : number;
  }
  if (values["paretic_side"]) body["paretic_side"] = values["paretic_side"];
  return body;
}

function patientForm(patient: Patient | null, onSaved: (p: Patient) => void): HTMLFormElement {
  const inputs = new Map<string, HTMLInputElement | HTMLSelectElement>();
  const input = (field: Field) => {
    const current = patient ? (patient[field.name as keyof Patient] as number | null) : null;
    const shown = current === null || current === undefined ? "" : field.percent ? String(Math.round(current * 100)) : String(current);
    const element = h("input", { name: field.name, type: "number", step: field.step, inputmode: "decimal", value: shown });
    inputs.set(field.name, element);
    return h("label", {}, `${field.label} (${field.unit})`, element);
  };
  const side = h(
    "select",
    { name: "paretic_side" },
    ["left", "right", "none"].map((value) => h("option", { value, selected: patient?.paretic_side === value }, value)),
  );
  inputs.set("paretic_side", side);
  const message = h("div", { class: "message" });
  const save = h("button", { type: "submit", class: "primary" }, patient ? "Save prescription" : "Create patient");
  const form = h(
    "form",
    { class: "card patient-form", "data-testid": patient ? "edit-patient" : "new-patient" },
    h("h2", {}, patient ? `Patient ${patient.code}` : "New patient"),
    h("div", { class: "grid" }, BODY_FIELDS.map(input), h("label", {}, "Paretic side", side)),
    h("h3", {}, "Prescription"),
    h("div", { class: "grid" }, PRESCRIPTION_FIELDS.map(input)),
    save,
    message,
  );
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const values: Record<string, string> = {};
    for (const [name, element] of inputs) values[name] = element.value;
    message.replaceChildren();
    for (const element of inputs.values()) element.removeAttribute("aria-invalid");
    save.disabled = true;
    try {
      const body = patientBody(values);
      const saved = patient ? await patch<Patient>(`/patients/${patient.id}`, body) : await post<Patient>("/patients", body);
      message.append(notice(patient ? "Prescription saved." : `Patient ${saved.code} created.`));
      onSaved(saved);
    } catch (error) {
      if (error instanceof ApiError) {
        for (const field of error.fields) inputs.get(field.field)?.setAttribute("aria-invalid", "true");
      }
      message.append(notice((error as Error).message, "error"));
    } finally {
      save.disabled = false;
    }
  });
  return form;
}

function startSessionForm(patient: Patient, devices: Device[]): HTMLElement {
  const device = h(
    "select",
    { name: "device_id", "aria-label": "Device" },
    devices.filter((d) => !d.revoked_at).map((d) => h("option", { value: String(d.id) }, `${d.serial} · ${d.name}`)),
  );
  const message = h("div", { class: "message" });
  const start = h("button", { type: "button", class: "primary", "data-testid": "new-session" }, "New session");
  start.addEventListener("click", async () => {
    start.disabled = true;
    message.replaceChildren();
    try {
      const session = await post<Session>("/sessions", { patient_id: patient.id, device_id: Number(device.value) });
      navigate(`/sessions/${session.id}`);
    } catch (error) {
      message.append(notice((error as Error).message, "error"));
      start.disabled = false;
    }
  });
  return h("div", { class: "card row" }, h("label", {}, "Device", device), start, message);
}

function sessionsList(patient: Patient): HTMLElement {
  const list = h("tbody");
  void get<{ data: Session[] }>(`/sessions?patient_id=${patient.id}&limit=50`).then((sessions) => {
    replaceChildren(
      list,
      sessions.data.map((s) =>
        h(
          "tr",
          {},
          h("td", {}, h("a", { href: `#/sessions/${s.id}` }, `Session ${s.id}`)),
          h("td", {}, h("span", { class: `pill state-${s.state.toLowerCase()}` }, s.state)),
          h("td", {}, localTime(s.started_at)),
          h("td", {}, localTime(s.stopped_at)),
          h("td", {}, h("a", { href: `#/sessions/${s.id}/report` }, "Report")),
        ),
      ),
    );
  });
  return h(
    "table",
    { class: "list", "data-testid": "sessions" },
    h("thead", {}, h("tr", {}, h("th", {}, "Session"), h("th", {}, "State"), h("th", {}, "Started"), h("th", {}, "Stopped"), h("th", {}, ""))),
    list,
  );
}

export function patientsPage(root: HTMLElement): void {
  const listBody = h("tbody");
  const detail = h("div", { class: "detail" });
  const status = h("div");
  let devices: Device[] = [];

  const show = (patient: Patient) => {
    replaceChildren(
      detail,
      patientForm(patient, (saved) => {
        void reload(saved.id);
      }),
      h("h2", {}, "Sessions"),
      startSessionForm(patient, devices),
      sessionsList(patient),
    );
  };

  const reload = async (selectId?: number) => {
    try {
      const [patients, deviceList] = await Promise.all([
        get<{ data: Patient[] }>("/patients?limit=500"),
        get<{ data: Device[] }>("/devices?limit=200"),
      ]);
      devices = deviceList.data;
      replaceChildren(
        listBody,
        patients.data.map((patient) =>
          h(
            "tr",
            { class: patient.id === selectId ? "selected" : undefined, dataset: { code: patient.code } },
            h("td", {}, h("button", { type: "button", class: "link", onclick: () => show(patient) }, patient.code)),
            h("td", {}, patient.paretic_side),
            h("td", { class: "num" }, `${patient.body_mass_kg} kg`),
            h("td", { class: "num" }, `${percent(patient.assistance_left_min)}–${percent(patient.assistance_left_max)}`),
            h("td", { class: "num" }, `${percent(patient.assistance_right_min)}–${percent(patient.assistance_right_max)}`),
            h("td", { class: "num" }, `${patient.gait_speed_min_km_h}–${patient.gait_speed_max_km_h} km/h`),
          ),
        ),
      );
      const selected = patients.data.find((p) => p.id === selectId);
      if (selected) show(selected);
      status.replaceChildren();
    } catch (error) {
      status.replaceChildren(notice((error as Error).message, "error"));
    }
  };

  const create = h("button", {
    type: "button",
    class: "primary",
    onclick: () => replaceChildren(detail, patientForm(null, (saved) => void reload(saved.id))),
  }, "New patient");
  root.replaceChildren(
    h(
      "section",
      { class: "patients" },
      h("div", { class: "row" }, h("h1", {}, "Patients"), create),
      status,
      h(
        "div",
        { class: "split" },
        h(
          "table",
          { class: "list", "data-testid": "patients" },
          h("thead", {}, h("tr", {}, h("th", {}, "Code"), h("th", {}, "Paretic"), h("th", {}, "Mass"), h("th", {}, "Left assist"), h("th", {}, "Right assist"), h("th", {}, "Speed"))),
          listBody,
        ),
        detail,
      ),
    ),
  );
  void reload();
}
