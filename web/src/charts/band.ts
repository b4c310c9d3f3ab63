/**
 * Mean ± sd over strides as a shaded band (paper Fig. 9): the data and options for uPlot, which fills between
 * two series natively (`bands`). The band's edges are series of their own, drawn without a line.
 */
import type uPlot from "uplot";

/** Degrees per radian: the report's angles are rad, the paper's figures degrees. */
export const DEG_PER_RAD = 180 / Math.PI;

export interface Profile {
  mean: number[];
  sd: number[];
}

export interface BandSeries {
  mean: number[];
  lower: number[];
  upper: number[];
}

/** `mean`, `mean − sd` and `mean + sd`, each times `scale` (e.g. `DEG_PER_RAD`); unequal lengths are refused. */
export function bandSeries(profile: Profile, scale = 1): BandSeries {
  if (profile.mean.length !== profile.sd.length) {
    throw new Error(`mean and sd differ in length: ${profile.mean.length} and ${profile.sd.length}`);
  }
  const mean = profile.mean.map((m) => m * scale);
  const sd = profile.sd.map((s) => Math.abs(s * scale));
  return { mean, lower: mean.map((m, i) => m - sd[i]!), upper: mean.map((m, i) => m + sd[i]!) };
}

/** A colour `#rrggbb` with an alpha, as `rgba(...)` (for the light-shaded sd area). */
export function withAlpha(hex: string, alpha: number): string {
  const match = /^#([0-9a-f]{2})([0-9a-f]{2})([0-9a-f]{2})$/i.exec(hex);
  if (!match) throw new Error(`expected a colour like #1f6feb, got ${hex}`);
  const [r, g, b] = match.slice(1).map((part) => parseInt(part, 16));
  return `rgba(${r}, ${g}, ${b}, ${alpha})`;
}

export interface BandLine {
  label: string;
  colour: string;
  profile: Profile;
  dash?: number[];
}

export interface BandChart {
  data: uPlot.AlignedData;
  series: uPlot.Series[];
  bands: uPlot.Band[];
}

/**
 * The series, bands and data of one chart of banded lines over the gait phase in percent.
 * Data columns: phase, then per line its mean, lower and upper edge (so line k's mean is series 1 + 3k).
 */
export function bandChart(phase: number[], lines: BandLine[], scale = 1, shadeAlpha = 0.18): BandChart {
  const data: (number[] | null[])[] = [phase.map((p) => p * 100)];
  const series: uPlot.Series[] = [{ label: "Gait phase (%)" }];
  const bands: uPlot.Band[] = [];
  for (const line of lines) {
    const band = bandSeries(line.profile, scale);
    const first = series.length;
    data.push(band.mean, band.lower, band.upper);
    series.push(
      { label: line.label, stroke: line.colour, width: 2, dash: line.dash, points: { show: false } },
      { label: `${line.label} − sd`, stroke: "transparent", width: 0, points: { show: false } },
      { label: `${line.label} + sd`, stroke: "transparent", width: 0, points: { show: false } },
    );
    bands.push({ series: [first + 2, first + 1], fill: withAlpha(line.colour, shadeAlpha) });
  }
  return { data: data as uPlot.AlignedData, series, bands };
}
