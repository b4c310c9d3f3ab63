/** The Design page's inputs as the API's query (pure): blank fields are left out, so the server's defaults apply. */

export interface DesignField {
  name: "tau_lim_nm" | "qdot_lim_rad_s" | "body_mass_kg" | "assist_fraction";
  label: string;
  unit: string;
  /** Shown in the field: the server's default (assist in percent). */
  initial: number;
  step: string;
  min: number;
  max: number;
  /** The field is in percent, the API takes a fraction. */
  percent?: boolean;
  testid?: string;
}

/** The server's defaults and bounds (`server/schemas/design.py`, `cowalk.actuator`, `cowalk.design_spec`). */
export const DESIGN_FIELDS: DesignField[] = [
  { name: "tau_lim_nm", label: "Pulley torque limit τ_lim", unit: "N·m", initial: 31.25, step: "0.25", min: 5, max: 100, testid: "design-tau-lim" },
  { name: "qdot_lim_rad_s", label: "Pulley speed limit q̇_lim", unit: "rad/s", initial: 15, step: "0.1", min: 5, max: 50, testid: "design-qdot-lim" },
  { name: "body_mass_kg", label: "Design body mass", unit: "kg", initial: 100, step: "1", min: 30, max: 150 },
  { name: "assist_fraction", label: "Assisted moment share", unit: "%", initial: 60, step: "1", min: 10, max: 100, percent: true },
];

export type QueryResult = { query: string; errors: Map<string, string> };

/** `tau_lim_nm=31.25&...` from the fields' texts; a text that is not a number, or is out of bounds, is an error. */
export function designQuery(values: Record<string, string>): QueryResult {
  const params = new URLSearchParams();
  const errors = new Map<string, string>();
  for (const field of DESIGN_FIELDS) {
    const raw = (values[field.name] ?? "").trim();
    if (raw === "") continue;
    const number = Number(raw);
    if (!Number.isFinite(number)) {
      errors.set(field.name, `${field.label}: enter a number`);
    } else if (number < field.min || number > field.max) {
      errors.set(field.name, `${field.label}: must be between ${field.min} and ${field.max} ${field.unit}`);
    } else {
      params.set(field.name, String(field.percent ? number / 100 : number));
    }
  }
  return { query: params.toString(), errors };
}

/** `fn` called `waitMs` after the last of a burst of calls (inputs recompute as the user stops typing). */
export function debounce<A extends unknown[]>(fn: (...args: A) => void, waitMs: number): { call: (...args: A) => void; cancel: () => void } {
  let timer: ReturnType<typeof setTimeout> | undefined;
  return {
    call: (...args: A) => {
      if (timer !== undefined) clearTimeout(timer);
      timer = setTimeout(() => {
        timer = undefined;
        fn(...args);
      }, waitMs);
    },
    cancel: () => {
      if (timer !== undefined) clearTimeout(timer);
      timer = undefined;
    },
  };
}
