/**
 * The session screen's live charts and their draw loop.
 *
 * Two uPlot charts (right leg, left leg), each hip and knee angle, desired (dashed) and actual, in degrees,
 * over the last `WINDOW_S` of device time; two torque–speed planes (pulleys, joints) over the last
 * `TRAIL_S`. A `requestAnimationFrame` loop redraws only when new telemetry arrived (`markDirty`), copying the
 * ring into arrays it reuses every frame. The container carries `data-stale`, `data-draws` and `data-last-t`
 * (newest plotted device time, s) for tests, and the loop keeps `window.__cowalkSessionPerf` (see
 * `live/perf.ts`).
 */
import uPlot from "uplot";
import { h } from "../../dom";
import { angleColumns, DEG_PER_RAD, jointChannels, LEGS, pulleyChannels, type Leg } from "../../live/channels";
import { newPerf, recordDraw, type SessionPerf } from "../../live/perf";
import type { SampleRing } from "../../live/ring";
import { TRAIL_S } from "../../live/torque_speed";
import { TorqueSpeedPlot } from "./torque_speed_plot";

/** The angle charts' time window, s. */
export const WINDOW_S = 10;

const HIP = "#1f6feb";
const KNEE = "#d4731a";
const ANGLE_SCALE = [DEG_PER_RAD, DEG_PER_RAD, DEG_PER_RAD, DEG_PER_RAD];

/** Degrees shown at least (hip and knee in walking stay inside), widened in 10° steps when data leaves it. */
function angleRange(_u: uPlot, min: number | null, max: number | null): [number, number] {
  const low = min === null || !Number.isFinite(min) ? -30 : Math.min(-30, Math.floor(min / 10) * 10);
  const high = max === null || !Number.isFinite(max) ? 80 : Math.max(80, Math.ceil(max / 10) * 10);
  return [low, high];
}

interface AngleChart {
  leg: Leg;
  plot: uPlot;
  host: HTMLElement;
  columns: number[];
  x: number[];
  ys: (number | null)[][];
  data: uPlot.AlignedData;
}

function angleChart(leg: Leg, host: HTMLElement, width: number, height: number): AngleChart {
  const x: number[] = [];
  const ys: (number | null)[][] = [[], [], [], []];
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
      scales: { x: { time: false, auto: false }, y: { auto: true, range: angleRange } },
      axes: [
        { size: 30, values: (_u, splits) => splits.map((s) => s.toFixed(0)), stroke: "#5b6675", grid: { stroke: "#eaeef2" } },
        { size: 44, label: "°", labelSize: 14, stroke: "#5b6675", grid: { stroke: "#eaeef2" } },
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
  return { leg, plot, host, columns: angleColumns(leg), x, ys, data };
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
    for (const chart of this.charts) {
      this.ring.copyWindow(from, chart.columns, ANGLE_SCALE, chart.x, chart.ys);
      chart.plot.batch(() => {
        chart.plot.setData(chart.data, false);
        chart.plot.setScale("x", { min: from, max: newest });
      });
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
