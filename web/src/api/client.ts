/**
 * The dashboard's only door to the server: same-origin fetch with the HttpOnly login cookie.
 *
 * Errors come back as `ApiError` carrying the server's message and, for 422, the offending fields and bounds,
 * its message in the therapist's words (`fields.ts`): "Gait speed: 9 km/h is outside this patient's
 * prescription (1.5 to 4.5 km/h)."
 */
import { fieldProblemText, type FieldProblem } from "./fields";
import type { components } from "./schema";

export type Schemas = components["schemas"];
export type User = Schemas["UserPublic"];
export type Patient = Schemas["PatientPublic"];
export type PatientCreate = Schemas["PatientCreate"];
export type PatientUpdate = Schemas["PatientUpdate"];
export type Device = Schemas["DevicePublic"];
export type DeviceLink = Schemas["DeviceLinkPublic"];
export type Session = Schemas["SessionPublic"];
export type SessionCreate = Schemas["SessionCreate"];
export type SessionState = Schemas["SessionState"];
export type SettingsUpdate = Schemas["SettingsUpdate"];
export type SettingChange = Schemas["SettingChangePublic"];
export type Alarm = Schemas["AlarmPublic"];

export const API = "/api/v1";

export type FieldError = FieldProblem;

export class ApiError extends Error {
  constructor(
    readonly status: number,
    message: string,
    readonly fields: FieldError[] = [],
  ) {
    super(message);
    this.name = "ApiError";
  }
}

/** Called on any 401 (expired or revoked login): the app goes back to the login screen. */
let onUnauthorized: () => void = () => undefined;

export function setUnauthorizedHandler(handler: () => void): void {
  onUnauthorized = handler;
}

const isRecord = (x: unknown): x is Record<string, unknown> => typeof x === "object" && x !== null && !Array.isArray(x);

/**
 * The server's error body (`ErrorPublic`: `detail` text; `ValidationErrorPublic`: `detail` list of
 * `{loc, msg, type, bound}`) as an `ApiError`; `sent` is the request's body, for the refused values.
 */
export function errorFromBody(status: number, body: unknown, sent?: unknown): ApiError {
  const detail = isRecord(body) ? body["detail"] : undefined;
  if (Array.isArray(detail)) {
    const fields: FieldError[] = [];
    for (const item of detail) {
      if (!isRecord(item)) continue;
      const location = Array.isArray(item["loc"]) ? (item["loc"] as unknown[]) : [];
      const field = location.filter((part) => part !== "body" && part !== "query" && part !== "path").join(".");
      // the server prefixes a validation message with the field's name: the label replaces it
      const raw = String(item["msg"] ?? "");
      const message = field && raw.startsWith(`${field}: `) ? raw.slice(field.length + 2) : raw;
      const kind = typeof item["type"] === "string" ? item["type"] : undefined;
      const bound = isRecord(item["bound"]) ? item["bound"] : null;
      const value = isRecord(sent) && field ? sent[field] : undefined;
      fields.push({ field, message, kind, bound, value });
    }
    const message = fields.map((f) => (f.field ? fieldProblemText(f) : f.message)).join(" ");
    return new ApiError(status, message || `The server refused this (HTTP ${status}).`, fields);
  }
  const message = typeof detail === "string" && detail ? detail : `request failed (HTTP ${status})`;
  return new ApiError(status, message);
}

/** `signal` aborts the request (it then fails as unreachable, status 0). */
export async function api<T>(method: string, path: string, body?: unknown, signal?: AbortSignal): Promise<T> {
  const init: RequestInit = { method, credentials: "same-origin", headers: { Accept: "application/json" } };
  if (signal) init.signal = signal;
  if (body !== undefined) {
    init.body = JSON.stringify(body);
    (init.headers as Record<string, string>)["Content-Type"] = "application/json";
  }
  let response: Response;
  try {
    response = await fetch(`${API}${path}`, init);
  } catch {
    throw new ApiError(0, "the server cannot be reached");
  }
  const text = await response.text();
  let parsed: unknown = undefined;
  if (text) {
    try {
      parsed = JSON.parse(text);
    } catch {
      parsed = undefined;
    }
  }
  if (!response.ok) {
    if (response.status === 401 && path !== "/auth/login") onUnauthorized();
    throw errorFromBody(response.status, parsed, body);
  }
  return parsed as T;
}

export const get = <T>(path: string): Promise<T> => api<T>("GET", path);
export const post = <T>(path: string, body?: unknown, signal?: AbortSignal): Promise<T> => api<T>("POST", path, body ?? {}, signal);
export const put = <T>(path: string, body: unknown): Promise<T> => api<T>("PUT", path, body);
export const patch = <T>(path: string, body: unknown): Promise<T> => api<T>("PATCH", path, body);

/** The live-stream WebSocket URL of a session, on the page's own origin. */
export function liveUrl(sessionId: number, location: Location = window.location): string {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  return `${scheme}//${location.host}${API}/sessions/${sessionId}/live`;
}
