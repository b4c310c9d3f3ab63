import { describe, expect, it } from "vitest";
import { CadenceMeter, StrideCounter } from "./cadence";

describe("CadenceMeter", () => {
  it("counts heel strikes of both legs per minute", () => {
    const meter = new CadenceMeter(8, 4);
    // gait period 1.41 s, legs half a cycle apart: a step every 0.705 s = 85.1 steps/min
    for (let i = 0; i < 10; i++) meter.addStrike(10 + i * 0.705);
    expect(meter.stepsPerMin(16.5)).toBeCloseTo(60 / 0.705, 6);
  });

  it("is unknown with fewer than two strikes and once the patient stopped", () => {
    const meter = new CadenceMeter(8, 4);
    expect(meter.stepsPerMin(0)).toBeNull();
    meter.addStrike(1);
    expect(meter.stepsPerMin(1.2)).toBeNull();
    meter.addStrike(2);
    expect(meter.stepsPerMin(2.5)).toBe(60);
    expect(meter.stepsPerMin(6.01)).toBeNull();
  });

  it("follows a change of pace over its last strikes only", () => {
    const meter = new CadenceMeter(4, 10);
    for (let i = 0; i < 6; i++) meter.addStrike(i * 1.0); // 60 steps/min
    for (let i = 1; i <= 4; i++) meter.addStrike(5 + i * 0.5); // 120 steps/min
    expect(meter.stepsPerMin(7)).toBe(120);
  });

  it("starts over when device time goes far back", () => {
    const meter = new CadenceMeter(8, 4);
    meter.addStrike(100);
    meter.addStrike(101);
    meter.addStrike(1);
    expect(meter.stepsPerMin(1)).toBeNull();
    meter.addStrike(1.5);
    expect(meter.stepsPerMin(1.5)).toBe(120);
  });
});

describe("StrideCounter", () => {
  it("unwraps the device's one-byte counter", () => {
    const counter = new StrideCounter();
    expect(counter.count).toBeNull();
    expect(counter.update(null)).toBeNull();
    expect(counter.update(250)).toBe(250);
    expect(counter.update(255)).toBe(255);
    expect(counter.update(2)).toBe(258);
    expect(counter.update(2)).toBe(258);
    expect(counter.update(null)).toBe(258);
    expect(counter.update(10)).toBe(266);
  });
});
