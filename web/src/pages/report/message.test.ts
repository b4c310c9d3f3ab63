import { describe, expect, it } from "vitest";
import { ApiError } from "../../api/client";
import { reportMessage } from "./message";

describe("reportMessage", () => {
  it("explains a 409 (no complete stride yet) and a 404 (never recorded) in plain words", () => {
    expect(reportMessage(new ApiError(409, "not enough strides"))).toMatch(/^The report appears once each leg has completed a stride/);
    expect(reportMessage(new ApiError(404, "report of session 3 not found"))).toMatch(/never recorded/);
  });

  it("asks for a refresh only when the page does not update by itself", () => {
    expect(reportMessage(new ApiError(409, "not enough strides"))).toMatch(/then refresh\.$/);
    expect(reportMessage(new ApiError(409, "not enough strides"), true)).toMatch(/this page updates by itself\.$/);
  });

  it("passes any other failure's text on", () => {
    expect(reportMessage(new ApiError(0, "the server cannot be reached"))).toBe("The report could not be loaded: the server cannot be reached");
    expect(reportMessage(new Error("boom"))).toBe("The report could not be loaded: boom");
  });
});
