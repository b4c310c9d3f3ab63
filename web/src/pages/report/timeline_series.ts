/** The settings timeline's step series and texts (pure): requested and applied settings over time. */
import type { SettingChange } from "../../api/client";
import { fixed } from "../../dom";

export type Values = SettingChange["requested"];

export interface TimelineSeries {
  /** Unix time, s. */
  t: number[];
  requestedLeftPct: (number | null)[];
  requestedRightPct: (number | null)[];
  requestedSpeedKmH: (number | null)[];
  appliedLeftPct: (number | null)[];
  appliedRightPct: (number | null)[];
  appliedSpeedKmH: (number | null)[];
}

interface Event {
  t: number;
  kind: "requested" | "applied";
  values: Values;
}

const seconds = (iso: string): number => Date.parse(iso) / 1000;

/**
 * Step series of the requested and the applied settings, one point per moment either changed (requested
 * before applied at the same moment), held until `endS` (the session's stop, or now). Applied is null until
 * the device first reports back. Times that do not parse are left out.
 */
export function timelineSeries(changes: SettingChange[], endS: number): TimelineSeries {
  const events: Event[] = [];
  for (const change of changes) {
    events.push({ t: seconds(change.requested_at), kind: "requested", values: change.requested });
    if (change.applied && change.applied_at) events.push({ t: seconds(change.applied_at), kind: "applied", values: change.applied });
  }
  const ordered = events.filter((e) => Number.isFinite(e.t)).sort((a, b) => a.t - b.t || (a.kind === "requested" ? -1 : 1));
  const out: TimelineSeries = { t: [], requestedLeftPct: [], requestedRightPct: [], requestedSpeedKmH: [], appliedLeftPct: [], appliedRightPct: [], appliedSpeedKmH: [] };
  let requested: Values | null = null;
  let applied: Values | null = null;
  const push = (t: number) => {
    const last = out.t.length - 1;
    if (last >= 0 && out.t[last] === t) for (const key of Object.keys(out) as (keyof TimelineSeries)[]) out[key].pop();
    out.t.push(t);
    out.requestedLeftPct.push(requested?.assistance_left_pct ?? null);
    out.requestedRightPct.push(requested?.assistance_right_pct ?? null);
    out.requestedSpeedKmH.push(requested?.gait_speed_km_h ?? null);
    out.appliedLeftPct.push(applied?.assistance_left_pct ?? null);
    out.appliedRightPct.push(applied?.assistance_right_pct ?? null);
    out.appliedSpeedKmH.push(applied?.gait_speed_km_h ?? null);
  };
  for (const event of ordered) {
    if (event.kind === "requested") requested = event.values;
    else applied = event.values;
    push(event.t);
  }
  const lastT = out.t[out.t.length - 1];
  if (lastT !== undefined && Number.isFinite(endS) && endS > lastT) push(endS);
  return out;
}

/** "50 % / 60 % · 2.0 km/h" (left / right assistance, gait speed). */
export function settingsText(values: Values | null | undefined): string {
  if (!values) return "—";
  return `L ${fixed(values.assistance_left_pct, 0)} % / R ${fixed(values.assistance_right_pct, 0)} % · ${fixed(values.gait_speed_km_h, 1)} km/h`;
}
