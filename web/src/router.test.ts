import { describe, expect, it } from "vitest";
import { matchPattern, matchRoute } from "./router";

const ROUTES = [
  { name: "patients", pattern: "/patients" },
  { name: "session", pattern: "/sessions/:id" },
  { name: "report", pattern: "/sessions/:id/report" },
];

describe("matchRoute", () => {
  it("finds the screen and its params", () => {
    expect(matchRoute(ROUTES, "#/sessions/12/report")).toEqual({ name: "report", params: { id: "12" } });
    expect(matchRoute(ROUTES, "#/sessions/7")).toEqual({ name: "session", params: { id: "7" } });
    expect(matchRoute(ROUTES, "#/patients")).toEqual({ name: "patients", params: {} });
  });

  it("refuses unknown paths and odd params", () => {
    expect(matchRoute(ROUTES, "#/nope")).toBeNull();
    expect(matchRoute(ROUTES, "")).toBeNull();
    expect(matchPattern("/sessions/:id", "/sessions/a%2Fb")).toBeNull();
    expect(matchPattern("/sessions/:id", "/sessions/1/extra")).toBeNull();
  });

  it("ignores a query after the path", () => {
    expect(matchPattern("/patients", "/patients?x=1")).toEqual({});
  });
});
