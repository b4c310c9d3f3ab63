import { describe, expect, it } from "vitest";
import { counted, noun } from "./plural";

describe("counted", () => {
  it("uses the singular for one and the plural otherwise", () => {
    expect(counted(1, "stride")).toBe("1 stride");
    expect(counted(0, "stride")).toBe("0 strides");
    expect(counted(2, "stride")).toBe("2 strides");
    expect(counted(12, "CAN node")).toBe("12 CAN nodes");
  });

  it("takes an irregular plural", () => {
    expect(counted(1, "alarm entry", "alarm entries")).toBe("1 alarm entry");
    expect(counted(3, "alarm entry", "alarm entries")).toBe("3 alarm entries");
  });
});

describe("noun", () => {
  it("gives the noun alone, for a count shown in its own element", () => {
    expect(noun(1, "stride")).toBe("stride");
    expect(noun(-1, "step")).toBe("step");
    expect(noun(1.5, "stride")).toBe("strides");
  });
});
