/**
 * Which telemetry columns the session screen keeps, in what order, and how a frame becomes a ring row.
 *
 * One ring holds them all: the angle charts read the 8 angle columns over 10 s, the torque–speed charts the
 * 16 torque/speed columns over the last 1.5 s.
 */

export const LEGS = ["right", "left"] as const;
export type Leg = (typeof LEGS)[number];
export const JOINTS = ["hip", "knee"] as const;
export type Joint = (typeof JOINTS)[number];
export const PULLEYS = ["a", "b"] as const;
export type Pulley = (typeof PULLEYS)[number];

/** The ring's columns (LIVE_COLUMNS names of `server/live/viewer.py`). */
export const RING_COLUMNS: readonly string[] = LEGS.flatMap((leg) => [
  `${leg}_hip_desired_rad`,
  `${leg}_hip_angle_rad`,
  `${leg}_knee_desired_rad`,
  `${leg}_knee_angle_rad`,
  `${leg}_pulley_a_torque_nm`,
  `${leg}_pulley_a_velocity_rad_s`,
  `${leg}_pulley_b_torque_nm`,
  `${leg}_pulley_b_velocity_rad_s`,
  `${leg}_hip_torque_nm`,
  `${leg}_hip_velocity_rad_s`,
  `${leg}_knee_torque_nm`,
  `${leg}_knee_velocity_rad_s`,
]);

export function column(name: string): number {
  const index = RING_COLUMNS.indexOf(name);
  if (index < 0) throw new RangeError(`${name} is not a ring column`);
  return index;
}

/** The 4 angle columns of one leg's chart: hip desired, hip actual, knee desired, knee actual. */
export function angleColumns(leg: Leg): number[] {
  return [
    column(`${leg}_hip_desired_rad`),
    column(`${leg}_hip_angle_rad`),
    column(`${leg}_knee_desired_rad`),
    column(`${leg}_knee_angle_rad`),
  ];
}

/** A torque–speed pair in the ring: which columns hold its torque (N·m) and speed (rad/s). */
export interface TorqueSpeedChannel {
  leg: Leg;
  name: string;
  torqueColumn: number;
  speedColumn: number;
}

export function pulleyChannels(): TorqueSpeedChannel[] {
  return LEGS.flatMap((leg) =>
    PULLEYS.map((p) => ({
      leg,
      name: p.toUpperCase(),
      torqueColumn: column(`${leg}_pulley_${p}_torque_nm`),
      speedColumn: column(`${leg}_pulley_${p}_velocity_rad_s`),
    })),
  );
}

export function jointChannels(): TorqueSpeedChannel[] {
  return LEGS.flatMap((leg) =>
    JOINTS.map((j) => ({
      leg,
      name: j,
      torqueColumn: column(`${leg}_${j}_torque_nm`),
      speedColumn: column(`${leg}_${j}_velocity_rad_s`),
    })),
  );
}

/**
 * Reads a telemetry frame's values into `row` (reused; length `RING_COLUMNS.length`), missing ones as NaN.
 * Returns `row`.
 */
export function frameRow(values: Record<string, number | null | undefined>, row: Float64Array): Float64Array {
  for (let i = 0; i < RING_COLUMNS.length; i++) {
    const v = values[RING_COLUMNS[i]!];
    row[i] = typeof v === "number" && Number.isFinite(v) ? v : NaN;
  }
  return row;
}

export const DEG_PER_RAD = 180 / Math.PI;
