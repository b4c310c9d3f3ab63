import { describe, expect, it } from "vitest";
import { errorFromBody, liveUrl } from "./client";

describe("errorFromBody", () => {
  it("names each refused field by its label, with the value sent, from a 422", () => {
    const error = errorFromBody(
      422,
      { detail: [{ loc: ["body", "gait_speed_km_h"], msg: "gait_speed_km_h: must be at most 4.5 km/h", type: "prescription", bound: { min: 1, max: 4.5 } }] },
      { gait_speed_km_h: 6 },
    );
    expect(error.status).toBe(422);
    expect(error.fields).toEqual([
      { field: "gait_speed_km_h", message: "must be at most 4.5 km/h", kind: "prescription", bound: { min: 1, max: 4.5 }, value: 6 },
    ]);
    expect(error.message).toBe("Gait speed: 6 km/h is outside this patient's prescription (1 to 4.5 km/h).");
  });

  it("keeps the server's text for other errors and never loses the status", () => {
    expect(errorFromBody(409, { detail: "session is STOPPED" }).message).toBe("session is STOPPED");
    expect(errorFromBody(500, "oops").message).toBe("request failed (HTTP 500)");
  });
});

describe("liveUrl", () => {
  it("uses the page's origin and wss behind https", () => {
    expect(liveUrl(3, { protocol: "https:", host: "clinic.example" } as Location)).toBe(
      "wss://clinic.example/api/v1/sessions/3/live",
    );
    expect(liveUrl(3, { protocol: "http:", host: "127.0.0.1:8000" } as Location)).toBe(
      "ws://127.0.0.1:8000/api/v1/sessions/3/live",
    );
  });
});
