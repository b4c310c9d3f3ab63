/**
 * The live stream's messages (`/api/v1/sessions/{id}/live`, see `server/api/routes/live.py`) and a parser
 * that refuses anything without a known shape, so the screen only ever handles what it understands.
 */

export interface HelloMessage {
  type: "hello";
  session_id: number;
  device_id: number;
  columns: string[];
  rate_hz: number;
  link: string | null;
}

export interface TelemetryMessage {
  type: "telemetry";
  t: number | null;
  values: Record<string, number | null>;
}

export interface HeartbeatMessage {
  type: "heartbeat";
  server_time_s: number;
  link: string | null;
  skipped: number;
}

export interface StrideMessage {
  type: "stride";
  leg: "left" | "right";
  t: number;
}

export interface AlarmMessage {
  type: "alarm";
  state: "raised" | "cleared";
  code: number;
  text?: string | null;
  severity?: string;
  alarm_id?: number;
}

export interface LinkMessage {
  type: "link";
  state: string;
  alarm_id?: number;
}

export interface NodeStatus {
  bus: string;
  node: number;
  state: string;
}

export interface StatusMessage {
  type: "status";
  nodes?: NodeStatus[];
  active_alarms?: number;
  time_s?: number;
}

export interface CommandMessage {
  type: "settings_applied" | "settings_ramping" | "settings_failed" | "command_acked" | "command_failed";
  command_id?: number;
  kind?: string;
  session_id?: number;
  error?: string | null;
  text?: string | null;
  expired?: boolean;
}

/** A session's state, or what its device does, changed (pushed to every screen watching the device). */
export interface SessionMessage {
  type: "session";
  session_id: number;
  state: string;
  cause: string;
  by?: string | null;
  text?: string | null;
}

export interface RecorderTroubleMessage {
  type: "recorder_trouble";
  dropped_blocks?: number;
  dropped_samples?: number;
}

export type LiveMessage =
  | HelloMessage
  | TelemetryMessage
  | HeartbeatMessage
  | StrideMessage
  | AlarmMessage
  | LinkMessage
  | StatusMessage
  | CommandMessage
  | SessionMessage
  | RecorderTroubleMessage;

const KNOWN = new Set([
  "hello",
  "telemetry",
  "heartbeat",
  "stride",
  "alarm",
  "link",
  "status",
  "settings_applied",
  "command_acked",
  "command_failed",
  "settings_ramping",
  "settings_failed",
  "session",
  "recorder_trouble",
]);

/** One WebSocket text frame as a `LiveMessage`, or null for anything not JSON or of an unknown type. */
export function parseLiveMessage(text: string): LiveMessage | null {
  let parsed: unknown;
  try {
    parsed = JSON.parse(text);
  } catch {
    return null;
  }
  if (typeof parsed !== "object" || parsed === null) return null;
  const message = parsed as Record<string, unknown>;
  const type = message["type"];
  if (typeof type !== "string" || !KNOWN.has(type)) return null;
  if (type === "telemetry" && (typeof message["values"] !== "object" || message["values"] === null)) return null;
  if (type === "stride" && (typeof message["t"] !== "number" || (message["leg"] !== "left" && message["leg"] !== "right"))) {
    return null;
  }
  if (type === "hello" && !Array.isArray(message["columns"])) return null;
  return message as unknown as LiveMessage;
}
