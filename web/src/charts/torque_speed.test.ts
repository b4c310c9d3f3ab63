import { describe, expect, it } from "vitest";
import { sdEllipse } from "./ellipse";
import { LIMIT_BOX, normaliseTrajectory, symmetricExtent, trajectoryEllipses } from "./torque_speed";

const pulley = {
  speed_mean_rad_s: [3, -6],
  torque_mean_nm: [12.5, -6.25],
  covariance: [
    [
      [2.25, 1.5],
      [1.5, 4],
    ],
    [
      [0, 0],
      [0, 0],
    ],
  ],
};

describe("normaliseTrajectory", () => {
  it("divides speed and torque by their limits and the covariance by the products (C' = D C D)", () => {
    const nu = normaliseTrajectory(pulley, 15, 31.25);
    expect(nu.speed).toEqual([0.2, -0.4]);
    expect(nu.torque).toEqual([0.4, -0.2]);
    expect(nu.covariance[0]![0][0]).toBeCloseTo(2.25 / 225);
    expect(nu.covariance[0]![0][1]).toBeCloseTo(1.5 / (15 * 31.25));
    expect(nu.covariance[0]![1][1]).toBeCloseTo(4 / 31.25 ** 2);
  });

  it("leaves joint units as they are without limits", () => {
    const joint = normaliseTrajectory(pulley);
    expect(joint.speed).toEqual(pulley.speed_mean_rad_s);
    expect(joint.covariance[0]).toEqual(pulley.covariance[0]);
  });

  it("gives the ellipse of the raw covariance, scaled: normalising commutes with the 1-sd ellipse", () => {
    const raw = sdEllipse(3, 12.5, pulley.covariance[0] as [[number, number], [number, number]]);
    const nu = normaliseTrajectory(pulley, 15, 31.25);
    const scaled = sdEllipse(nu.speed[0]!, nu.torque[0]!, nu.covariance[0]!);
    // Same set of points (possibly starting elsewhere): each scaled point lies on the scaled raw outline.
    const onRaw = raw.x.map((x, i) => [x / 15, raw.y[i]! / 31.25] as const);
    for (let i = 0; i < scaled.x.length; i++) {
      const nearest = Math.min(...onRaw.map(([x, y]) => Math.hypot(x - scaled.x[i]!, y - scaled.y[i]!)));
      expect(nearest).toBeLessThan(0.01);
    }
  });

  it("refuses limits that are not > 0", () => {
    expect(() => normaliseTrajectory(pulley, 0, 31.25)).toThrow(/limits must be > 0/);
  });
});

describe("trajectoryEllipses and symmetricExtent", () => {
  it("draws one ellipse per selected phase point and a range covering everything with room", () => {
    const trajectory = normaliseTrajectory(pulley, 15, 31.25);
    const ellipses = trajectoryEllipses(trajectory, 50);
    expect(ellipses.length).toBe(1);
    expect(symmetricExtent([LIMIT_BOX], "x", 0.5)).toBeCloseTo(1.1);
    expect(symmetricExtent([{ x: [-3, 2], y: [0.1, 0.2] }], "y", 1.2)).toBe(1.2);
    expect(symmetricExtent([{ x: [-3, NaN], y: [] }], "x", 1)).toBeCloseTo(3.3);
  });
});
