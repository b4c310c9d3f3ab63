/**
 * The session screen's live charts and their draw loop.
 *
 * Two uPlot charts (right leg, left leg), each hip and knee angle, desired (dashed) and actual, in degrees,
 * over the last `WINDOW_S` of device time (x: seconds before the newest sample, a fixed scale, so uPlot does
 * not recompute its axes per frame; y: a fixed range widened in 10° steps); two torque–speed planes (pulleys, joints) over the last
 * `TRAIL_S`. A `requestAnimationFrame` loop redraws only when new telemetry arrived (`markDirty`), copying the
 * ring into arrays it reuses every frame. The container carries `data-stale`, `data-draws` and `data-last-t`
 * (newest plotted device time, s) for tests, and the loop keeps `window.__cowalkSessionPerf` (see
 * `live/perf.ts`).
 */
import uPlot from "uplot";
import { h } from "../../dom";
import { angleColumns, DEG_PER_RAD, jointChannels, LEGS, pulleyChannels, type Leg } from "../../live/channels";
import { angleRangeDeg } from "../../live/angle_range";
import { newPerf, recordDraw, type SessionPerf } from "../../live/perf";
import type { SampleRing, ValueExtent } from "../../live/ring";
import { TRAIL_S } from "../../live/torque_speed";
import { TorqueSpeedPlot } from "./torque_speed_plot";

/** Axis values at 14 px, as every value on the screen. */
const AXIS_FONT = "14px system-ui, sans-serif";

/** The angle charts' time window, s. */
export const WINDOW_S = 10;

const HIP = "#1f6feb";
const KNEE = "#d4731a";
const ANGLE_SCALE = [DEG_PER_RAD, DEG_PER_RAD, DEG_PER_RAD, DEG_PER_RAD];

/** The x axis: seconds before the newest sample ("now"), a fixed scale that slides with the data. */
const secondsAgo = (_u: uPlot, splits: number[]) => splits.map((s) => (Math.abs(s) < 1e-9 ? "now" : `−${Math.abs(s).toFixed(0)} s`));

interface AngleChart {
  leg: Leg;
  plot: uPlot;
  host: HTMLElement;
  columns: number[];
  x: number[];
  ys: (number | null)[][];
  data: uPlot.AlignedData;
  /** The y range shown (degrees) and the data's extent of the last frame, reused frame after frame. */
  range: { low: number; high: number };
  next: { low: number; high: number };
  extent: ValueExtent;
}

function angleChart(leg: Leg, host: HTMLElement, width: number, height: number): AngleChart {
  const x: number[] = [];
  const ys: (number | null)[][] = [[], [], [], []];
  const range = { low: -30, high: 80 };
  const data = [x, ...ys] as unknown as uPlot.AlignedData;
  const series = (label: string, stroke: string, desired: boolean): uPlot.Series => ({
    label,
    stroke,
    width: desired ? 1.5 : 2.25,
    dash: desired ? [7, 5] : undefined,
    points: { show: false },
    spanGaps: false,
  });
  const plot = new uPlot(
    {
      width,
      height,
      pxAlign: false,
      cursor: { show: false },
      legend: { show: false },
      scales: {
        x: { time: false, auto: false, range: () => [-WINDOW_S, 0] },
        y: { auto: false, range: () => [range.low, range.high] },
      },
      axes: [
        { size: 32, font: AXIS_FONT, values: secondsAgo, stroke: "#5b6675", grid: { stroke: "#eaeef2" } },
        { size: 46, font: AXIS_FONT, labelFont: AXIS_FONT, label: "°", labelSize: 16, stroke: "#5b6675", grid: { stroke: "#eaeef2" } },
      ],
      series: [
        { label: "device time (s)" },
        series("hip desired", HIP, true),
        series("hip", HIP, false),
        series("knee desired", KNEE, true),
        series("knee", KNEE, false),
      ],
    },
    data,
    host,
  );
  plot.setScale("x", { min: -WINDOW_S, max: 0 });
  return { leg, plot, host, columns: angleColumns(leg), x, ys, data, range, next: { low: -30, high: 80 }, extent: { min: NaN, max: NaN } };
}

export class LiveCharts {
  readonly element: HTMLElement;
  private readonly charts: AngleChart[] = [];
  private readonly pulleys: TorqueSpeedPlot;
  private readonly joints: TorqueSpeedPlot;
  private readonly staleLabel: HTMLElement;
  private readonly observer: ResizeObserver;
  private dirty = false;
  private frameId = 0;
  private readonly perf: SessionPerf;
  /** Per chart, its data commit (made once: no closure per frame). */
  private readonly commits: (() => void)[];

  constructor(private readonly ring: SampleRing) {
    this.perf = newPerf();
    window.__cowalkSessionPerf = this.perf;
    this.staleLabel = h("div", { class: "stale-label", role: "status" }, "STALE — waiting for data");
    const hosts = LEGS.map(() => h("div", { class: "angle-host" }));
    const key = (text: string, colour: string, dashed: boolean) =>
      h("span", { class: "angle-key" }, h("i", { class: `angle-swatch${dashed ? " dashed" : ""}`, style: `border-color:${colour}` }), text);
    const angleBlocks = LEGS.map((leg, i) =>
      h(
        "figure",
        { class: `angle-chart angle-${leg}`, "data-testid": `chart-angles-${leg}` },
        h(
          "figcaption",
          {},
          h("span", { class: "angle-title" }, `${leg === "right" ? "Right" : "Left"} leg, angle (°)`),
          key("hip", HIP, false),
          key("hip desired", HIP, true),
          key("knee", KNEE, false),
          key("knee desired", KNEE, true),
        ),
        hosts[i],
      ),
    );
    this.pulleys = new TorqueSpeedPlot("pulley", pulleyChannels(), "chart-pulley-ts");
    this.joints = new TorqueSpeedPlot("joint", jointChannels(), "chart-joint-ts");
    this.element = h(
      "section",
      { class: "live-charts", "data-testid": "charts", "data-stale": "true", "data-draws": "0", "data-last-t": "" },
      this.staleLabel,
      h("div", { class: "angle-charts" }, angleBlocks),
      h("div", { class: "ts-charts" }, this.pulleys.element, this.joints.element),
    );
    LEGS.forEach((leg, i) => this.charts.push(angleChart(leg, hosts[i]!, 600, 170)));
    this.commits = this.charts.map((chart) => () => chart.plot.setData(chart.data));
    this.observer = new ResizeObserver(() => this.fit());
    this.observer.observe(this.element);
    for (const host of hosts) this.observer.observe(host);
    this.frameId = requestAnimationFrame(this.frame);
  }

  /** New telemetry arrived: redraw at the next animation frame. */
  markDirty(): void {
    this.dirty = true;
  }

  setStale(stale: boolean, reason: string): void {
    const value = stale ? "true" : "false";
    if (this.element.dataset["stale"] !== value) this.element.dataset["stale"] = value;
    const text = stale ? `STALE — ${reason}` : "";
    if (this.staleLabel.textContent !== text) this.staleLabel.textContent = text;
  }

  private fit(): void {
    for (const chart of this.charts) {
      const width = Math.floor(chart.host.clientWidth);
      const height = Math.max(120, Math.floor(chart.host.clientHeight) || 170);
      if (width > 0 && (width !== chart.plot.width || height !== chart.plot.height)) {
        chart.plot.setSize({ width, height });
      }
    }
    for (const plot of [this.pulleys, this.joints]) plot.fit();
    this.dirty = true;
  }

  private readonly frame = (): void => {
    this.frameId = requestAnimationFrame(this.frame);
    if (!this.dirty) return;
    this.dirty = false;
    const started = performance.now();
    const newest = this.ring.newestTime();
    if (!Number.isFinite(newest)) return;
    const from = newest - WINDOW_S;
    for (let c = 0; c < this.charts.length; c++) {
      const chart = this.charts[c]!;
      // x: seconds before the newest sample, so the x scale never changes; y: changes in 10° steps, rarely
      this.ring.copyWindow(from, chart.columns, ANGLE_SCALE, chart.x, chart.ys, newest, chart.extent);
      const next = angleRangeDeg(chart.extent.min, chart.extent.max, chart.next);
      const plot = chart.plot;
      if (next.low !== chart.range.low || next.high !== chart.range.high) {
        chart.range.low = next.low;
        chart.range.high = next.high;
        plot.batch(() => {
          plot.setScale("y", { min: next.low, max: next.high });
          plot.setData(chart.data);
        });
      } else {
        plot.batch(this.commits[c]!);
      }
    }
    this.pulleys.draw(this.ring, newest - TRAIL_S);
    this.joints.draw(this.ring, newest - TRAIL_S);
    recordDraw(this.perf, performance.now() - started);
    this.element.dataset["draws"] = String(this.perf.draws);
    this.element.dataset["lastT"] = String(newest);
  };

  destroy(): void {
    cancelAnimationFrame(this.frameId);
    this.observer.disconnect();
    for (const chart of this.charts) chart.plot.destroy();
    if (window.__cowalkSessionPerf === this.perf) delete window.__cowalkSessionPerf;
  }
}
