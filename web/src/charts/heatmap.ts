/**
 * A heat map of a value over a rectangular grid (the pulley-ratio cost J(γa, γb), paper Fig. 5), drawn on
 * a canvas, with its colour bar. The colour scale and the axis mapping are pure; `drawHeatmap` only paints.
 */

export type Rgb = [number, number, number];

/** Viridis at 9 stops (matplotlib's): dark blue (low cost) to yellow (high), readable in greyscale. */
const STOPS: Rgb[] = [
  [68, 1, 84],
  [71, 44, 122],
  [59, 81, 139],
  [44, 113, 142],
  [33, 144, 141],
  [39, 173, 129],
  [92, 200, 99],
  [170, 220, 50],
  [253, 231, 37],
];

/** The colour of `t` in [0, 1] (clamped; NaN is grey), linearly between the stops. */
export function colourAt(t: number): Rgb {
  if (!Number.isFinite(t)) return [160, 160, 160];
  const x = Math.min(1, Math.max(0, t)) * (STOPS.length - 1);
  const i = Math.min(STOPS.length - 2, Math.floor(x));
  const f = x - i;
  const [a, b] = [STOPS[i]!, STOPS[i + 1]!];
  return [0, 1, 2].map((k) => Math.round(a[k]! + (b[k]! - a[k]!) * f)) as Rgb;
}

export interface Domain {
  low: number;
  high: number;
}

/**
 * The colour domain: from the lowest value to the `quantile` of the finite values (higher values share the
 * top colour), so the few huge costs at tiny ratios do not wash out the valley.
 */
export function colourDomain(values: number[][], quantile = 0.9): Domain {
  const flat = values.flat().filter(Number.isFinite).sort((a, b) => a - b);
  if (flat.length === 0) return { low: 0, high: 1 };
  const low = flat[0]!;
  const high = flat[Math.min(flat.length - 1, Math.floor(quantile * (flat.length - 1)))]!;
  return { low, high: high > low ? high : low + 1 };
}

/** Where `value` falls in the domain, 0–1, clamped. */
export function domainFraction(value: number, domain: Domain): number {
  return Math.min(1, Math.max(0, (value - domain.low) / (domain.high - domain.low)));
}

/** A linear map from data to pixels: `low` → `pixelLow`, `high` → `pixelHigh`. */
export function linearMap(low: number, high: number, pixelLow: number, pixelHigh: number): (value: number) => number {
  const slope = (pixelHigh - pixelLow) / (high - low);
  return (value) => pixelLow + (value - low) * slope;
}

/** Grid cell edges around each grid value: midpoints between neighbours, half a step beyond the ends. */
export function cellEdges(values: number[]): number[] {
  if (values.length === 0) return [];
  if (values.length === 1) return [values[0]! - 0.5, values[0]! + 0.5];
  const edges = [values[0]! - (values[1]! - values[0]!) / 2];
  for (let i = 0; i < values.length - 1; i++) edges.push((values[i]! + values[i + 1]!) / 2);
  const n = values.length;
  edges.push(values[n - 1]! + (values[n - 1]! - values[n - 2]!) / 2);
  return edges;
}

/** Round tick values between `low` and `high`, about `count` of them, on 1-2-5 steps. */
export function ticks(low: number, high: number, count = 5): number[] {
  if (!(high > low)) return [low];
  const raw = (high - low) / count;
  const power = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((m) => m * power).find((s) => s >= raw) ?? raw;
  const out: number[] = [];
  for (let v = Math.ceil(low / step) * step; v <= high + step * 1e-9; v += step) out.push(Number(v.toFixed(10)));
  return out;
}

/** Decimals that tell ticks `step` apart: 0.5 → 1, 0.05 → 2, 2 → 0. */
export function tickDigits(ticksShown: number[]): number {
  if (ticksShown.length < 2) return 1;
  const step = Math.abs(ticksShown[1]! - ticksShown[0]!);
  return Math.min(4, Math.max(0, -Math.floor(Math.log10(step) + 1e-9)));
}

export interface Frame {
  left: number;
  top: number;
  width: number;
  height: number;
}

export interface HeatmapInput {
  x: number[];
  y: number[];
  /** value[i][k] at (x[i], y[k]). */
  value: number[][];
  domain: Domain;
}

/** Paints the cells into `frame` of a 2D context; returns the data→pixel maps for overlays. */
export function drawHeatmap(
  ctx: CanvasRenderingContext2D,
  frame: Frame,
  input: HeatmapInput,
): { px: (x: number) => number; py: (y: number) => number } {
  const xe = cellEdges(input.x);
  const ye = cellEdges(input.y);
  const px = linearMap(xe[0]!, xe[xe.length - 1]!, frame.left, frame.left + frame.width);
  const py = linearMap(ye[0]!, ye[ye.length - 1]!, frame.top + frame.height, frame.top);
  for (let i = 0; i < input.x.length; i++) {
    const x0 = px(xe[i]!);
    const x1 = px(xe[i + 1]!);
    for (let k = 0; k < input.y.length; k++) {
      const [r, g, b] = colourAt(domainFraction(input.value[i]?.[k] ?? NaN, input.domain));
      ctx.fillStyle = `rgb(${r}, ${g}, ${b})`;
      const y0 = py(ye[k + 1]!);
      const y1 = py(ye[k]!);
      // Cells overlap by a pixel's fraction so no seams show between them.
      ctx.fillRect(Math.floor(x0), Math.floor(y0), Math.ceil(x1 - x0) + 1, Math.ceil(y1 - y0) + 1);
    }
  }
  return { px, py };
}

/** Paints a vertical colour bar (low at the bottom) into `frame`. */
export function drawColourBar(ctx: CanvasRenderingContext2D, frame: Frame): void {
  for (let row = 0; row < frame.height; row++) {
    const [r, g, b] = colourAt(1 - row / Math.max(1, frame.height - 1));
    ctx.fillStyle = `rgb(${r}, ${g}, ${b})`;
    ctx.fillRect(frame.left, frame.top + row, frame.width, 1);
  }
}
