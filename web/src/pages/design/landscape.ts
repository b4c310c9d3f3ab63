/**
 * The cost landscape J(γa, γb) as a heat map (paper Fig. 5) with a colour bar, the optimal region's bounding
 * box, and the chosen, built and paper ratios marked.
 */
import type { Schemas } from "../../api/client";
import { cellEdges, colourDomain, drawColourBar, drawHeatmap, linearMap, tickDigits, ticks, type Frame } from "../../charts/heatmap";

export type Design = Schemas["PulleyRatioDesignPublic"];
export type Landscape = Schemas["CostLandscapePublic"];

export interface Marker {
  key: "chosen" | "built" | "paper";
  label: string;
  shape: "circle" | "square" | "diamond";
  colour: string;
}

export const MARKERS: Marker[] = [
  { key: "chosen", label: "Chosen (tie-break)", shape: "circle", colour: "#ffffff" },
  { key: "built", label: "Built (1.86, 0.64)", shape: "square", colour: "#ff7b72" },
  { key: "paper", label: "Paper (1.88, 0.67)", shape: "diamond", colour: "#79c0ff" },
];

const INK = "#1b2330";
const FONT = "12px system-ui, sans-serif";
const MARGIN = { left: 62, right: 92, top: 12, bottom: 44 };

function marker(ctx: CanvasRenderingContext2D, x: number, y: number, m: Marker): void {
  const r = 7;
  ctx.beginPath();
  if (m.shape === "circle") ctx.arc(x, y, r, 0, 2 * Math.PI);
  else if (m.shape === "square") ctx.rect(x - r * 0.85, y - r * 0.85, r * 1.7, r * 1.7);
  else {
    ctx.moveTo(x, y - r * 1.2);
    ctx.lineTo(x + r, y);
    ctx.lineTo(x, y + r * 1.2);
    ctx.lineTo(x - r, y);
    ctx.closePath();
  }
  ctx.fillStyle = m.colour;
  ctx.fill();
  ctx.lineWidth = 1.5;
  ctx.strokeStyle = INK;
  ctx.stroke();
}

/**
 * Draws the whole figure of `landscape` (the design's full or zoomed one) on `canvas` at `widthPx` × `heightPx`
 * CSS pixels (sharp on high-DPI screens).
 */
export function drawLandscape(canvas: HTMLCanvasElement, design: Design, landscape: Landscape, widthPx: number, heightPx: number): void {
  const ratio = window.devicePixelRatio || 1;
  canvas.width = Math.round(widthPx * ratio);
  canvas.height = Math.round(heightPx * ratio);
  canvas.style.width = `${widthPx}px`;
  canvas.style.height = `${heightPx}px`;
  const ctx = canvas.getContext("2d");
  if (!ctx) return;
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  ctx.clearRect(0, 0, widthPx, heightPx);
  const plot: Frame = { left: MARGIN.left, top: MARGIN.top, width: widthPx - MARGIN.left - MARGIN.right, height: heightPx - MARGIN.top - MARGIN.bottom };
  const { gamma_a: xs, gamma_b: ys, j } = landscape;
  const domain = colourDomain(j);
  const { px, py } = drawHeatmap(ctx, plot, { x: xs, y: ys, value: j, domain });

  // The optimal region's bounding box: white over black, visible on every colour.
  const region = design.optimal_region;
  const [x0, x1] = region.gamma_a.map(px) as [number, number];
  const [y0, y1] = region.gamma_b.map(py) as [number, number];
  const box = { x: x0, y: y1, w: Math.max(2, x1 - x0), h: Math.max(2, y0 - y1) };
  ctx.save();
  ctx.beginPath();
  ctx.rect(plot.left, plot.top, plot.width, plot.height);
  ctx.clip();
  ctx.lineWidth = 3;
  ctx.strokeStyle = INK;
  ctx.strokeRect(box.x, box.y, box.w, box.h);
  ctx.lineWidth = 1.5;
  ctx.setLineDash([5, 3]);
  ctx.strokeStyle = "#ffffff";
  ctx.strokeRect(box.x, box.y, box.w, box.h);
  ctx.setLineDash([]);
  for (const m of MARKERS) marker(ctx, px(design[m.key].gamma_a), py(design[m.key].gamma_b), m);
  ctx.restore();

  // Axes.
  ctx.fillStyle = INK;
  ctx.strokeStyle = INK;
  ctx.lineWidth = 1;
  ctx.font = FONT;
  ctx.strokeRect(plot.left, plot.top, plot.width, plot.height);
  const xe = cellEdges(xs);
  const ye = cellEdges(ys);
  const [xLow, xHigh, yLow, yHigh] = [xe[0]!, xe[xe.length - 1]!, ye[0]!, ye[ye.length - 1]!];
  ctx.textAlign = "center";
  ctx.textBaseline = "top";
  const xTicks = ticks(xLow, xHigh, 8);
  for (const t of xTicks) {
    const x = px(t);
    ctx.beginPath();
    ctx.moveTo(x, plot.top + plot.height);
    ctx.lineTo(x, plot.top + plot.height + 4);
    ctx.stroke();
    ctx.fillText(t.toFixed(tickDigits(xTicks)), x, plot.top + plot.height + 6);
  }
  ctx.fillText("γa = r_A / r_C", plot.left + plot.width / 2, plot.top + plot.height + 24);
  ctx.textAlign = "right";
  ctx.textBaseline = "middle";
  const yTicks = ticks(yLow, yHigh, 8);
  for (const t of yTicks) {
    const y = py(t);
    ctx.beginPath();
    ctx.moveTo(plot.left - 4, y);
    ctx.lineTo(plot.left, y);
    ctx.stroke();
    ctx.fillText(t.toFixed(tickDigits(yTicks)), plot.left - 6, y);
  }
  ctx.save();
  ctx.translate(12, plot.top + plot.height / 2);
  ctx.rotate(-Math.PI / 2);
  ctx.textAlign = "center";
  ctx.fillText("γb = r_B / r_C", 0, 0);
  ctx.restore();

  // Colour bar.
  const bar: Frame = { left: plot.left + plot.width + 16, top: plot.top, width: 14, height: plot.height };
  drawColourBar(ctx, bar);
  ctx.strokeRect(bar.left, bar.top, bar.width, bar.height);
  const by = linearMap(domain.low, domain.high, bar.top + bar.height, bar.top);
  ctx.textAlign = "left";
  ctx.fillStyle = INK;
  const barTicks = ticks(domain.low, domain.high, 6);
  const barDigits = tickDigits(barTicks);
  for (const t of barTicks) {
    if (by(t) - bar.top > 20) ctx.fillText(t.toFixed(barDigits), bar.left + bar.width + 4, by(t));
  }
  ctx.fillText(`≥ ${domain.high.toFixed(barDigits)}`, bar.left + bar.width + 4, bar.top + 5);
}

/** The colour bar's top value: costs at or above it share the top colour. */
export function colourTop(landscape: Landscape): number {
  return colourDomain(landscape.j).high;
}
