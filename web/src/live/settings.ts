/**
 * Session settings as the therapist edits them: assistance per leg (0–100 %) and gait speed (km/h).
 *
 * The inputs are bounded by the patient's prescription (`PatientPublic`: assistance as 0–1 fractions, speed
 * in km/h). A change is summarised old → new for a confirm step before it is sent; the server checks again
 * (device hard bounds, prescription, step size) and its refusal is shown as it names the field and bound.
 */
import { FIELDS } from "../api/fields";

export const SETTING_FIELDS = ["assistance_left_pct", "assistance_right_pct", "gait_speed_km_h"] as const;
export type SettingField = (typeof SETTING_FIELDS)[number];
export type Settings = Record<SettingField, number>;

export interface Bound {
  min: number;
  max: number;
}
export type Bounds = Record<SettingField, Bound>;

/** Labels and units from the dashboard's one field table (`api/fields.ts`). */
export const FIELD_LABEL = Object.fromEntries(SETTING_FIELDS.map((f) => [f, FIELDS[f]!.label])) as Record<SettingField, string>;
export const FIELD_UNIT = Object.fromEntries(SETTING_FIELDS.map((f) => [f, FIELDS[f]!.unit])) as Record<SettingField, string>;

/** Input step per field. */
export const FIELD_STEP: Record<SettingField, number> = {
  assistance_left_pct: 1,
  assistance_right_pct: 1,
  gait_speed_km_h: 0.1,
};

export interface Prescription {
  assistance_left_min: number;
  assistance_left_max: number;
  assistance_right_min: number;
  assistance_right_max: number;
  gait_speed_min_km_h: number;
  gait_speed_max_km_h: number;
}

const round = (value: number, digits: number): number => Math.round(value * 10 ** digits) / 10 ** digits;

/** The prescription as input bounds in the API's units (percent, km/h). */
export function prescriptionBounds(p: Prescription): Bounds {
  return {
    assistance_left_pct: { min: round(p.assistance_left_min * 100, 3), max: round(p.assistance_left_max * 100, 3) },
    assistance_right_pct: { min: round(p.assistance_right_min * 100, 3), max: round(p.assistance_right_max * 100, 3) },
    gait_speed_km_h: { min: p.gait_speed_min_km_h, max: p.gait_speed_max_km_h },
  };
}

/** A value as the therapist reads it: "40 %", "2.5 km/h". */
export function formatSetting(field: SettingField, value: number | null | undefined): string {
  if (value === null || value === undefined || !Number.isFinite(value)) return "—";
  return field === "gait_speed_km_h" ? `${value.toFixed(1)} km/h` : `${Math.round(value)} %`;
}

export interface FieldProblem {
  field: SettingField;
  message: string;
}

/** Parses the inputs' texts; a blank, non-number or out-of-prescription value is a problem for that field. */
export function parseSettings(
  texts: Record<SettingField, string>,
  bounds: Bounds,
): { values: Settings | null; problems: FieldProblem[] } {
  const problems: FieldProblem[] = [];
  const values = {} as Settings;
  for (const field of SETTING_FIELDS) {
    const raw = texts[field].trim();
    const number = raw === "" ? NaN : Number(raw);
    const label = FIELD_LABEL[field];
    const { min, max } = bounds[field];
    if (!Number.isFinite(number)) {
      problems.push({ field, message: `${label}: enter a number` });
    } else if (number < min || number > max) {
      problems.push({
        field,
        message: `${label}: ${formatSetting(field, number)} is outside the prescription (${formatSetting(field, min)} to ${formatSetting(field, max)})`,
      });
    }
    values[field] = number;
  }
  return { values: problems.length ? null : values, problems };
}

export interface SettingChangeLine {
  field: SettingField;
  label: string;
  from: string;
  to: string;
}

/** Tolerance below which a value counts as unchanged, per field (its display resolution). */
const SAME: Record<SettingField, number> = {
  assistance_left_pct: 0.5,
  assistance_right_pct: 0.5,
  gait_speed_km_h: 0.05,
};

/** The fields that change from `old` to `next`, as "Left assistance: 40 % → 50 %" lines. */
export function settingsDiff(old: Settings, next: Settings): SettingChangeLine[] {
  return SETTING_FIELDS.filter((f) => Math.abs(next[f] - old[f]) >= SAME[f]).map((field) => ({
    field,
    label: FIELD_LABEL[field],
    from: formatSetting(field, old[field]),
    to: formatSetting(field, next[field]),
  }));
}

/** The confirm step's summary text, one line per change (empty: nothing changes). */
export function confirmSummary(lines: readonly SettingChangeLine[]): string[] {
  return lines.map((line) => `${line.label}: ${line.from} → ${line.to}`);
}

/** Settings out of a `SettingValues` (requested or applied) object. */
export function settingsOf(values: Settings | null | undefined): Settings | null {
  if (!values) return null;
  return {
    assistance_left_pct: values.assistance_left_pct,
    assistance_right_pct: values.assistance_right_pct,
    gait_speed_km_h: values.gait_speed_km_h,
  };
}
