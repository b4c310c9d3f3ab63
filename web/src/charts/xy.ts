/**
 * An x–y chart of closed trajectories (torque against speed, paper Fig. 10) on uPlot's faceted mode
 * (`mode: 2`, each series its own x and y), with the sd ellipses drawn under the lines by a plugin.
 */
import uPlot from "uplot";
import type { Polygon } from "./ellipse";
import { withAlpha } from "./band";

export interface XyLine {
  label: string;
  colour: string;
  line: Polygon;
  /** Shaded outlines drawn under the line in the line's colour (the sd ellipses). */
  shades?: Polygon[];
  dash?: number[];
  width?: number;
}

/** Fills each line's shades before the series are drawn (hook `drawAxes`: after the grid, under the lines). */
export function shadesPlugin(lines: XyLine[], alpha = 0.12): uPlot.Plugin {
  return {
    hooks: {
      drawAxes: (u: uPlot) => {
        const ctx = u.ctx;
        const { left, top, width, height } = u.bbox;
        ctx.save();
        ctx.beginPath();
        ctx.rect(left, top, width, height);
        ctx.clip();
        for (const line of lines) {
          ctx.fillStyle = withAlpha(line.colour, alpha);
          for (const shade of line.shades ?? []) {
            if (shade.x.length < 3) continue;
            ctx.beginPath();
            for (let i = 0; i < shade.x.length; i++) {
              const x = u.valToPos(shade.x[i]!, "x", true);
              const y = u.valToPos(shade.y[i]!, "y", true);
              if (i === 0) ctx.moveTo(x, y);
              else ctx.lineTo(x, y);
            }
            ctx.closePath();
            ctx.fill();
          }
        }
        ctx.restore();
      },
    },
  };
}

export interface XyChart {
  options: Omit<uPlot.Options, "width" | "height">;
  data: uPlot.AlignedData;
}

/** Options and faceted data of an x–y chart over fixed ranges `[-xRange, xRange]` × `[-yRange, yRange]`. */
export function xyChart(lines: XyLine[], axes: { x: string; y: string }, xRange: number, yRange: number): XyChart {
  const linear = uPlot.paths.linear!();
  const series: uPlot.Series[] = [
    {},
    ...lines.map((line) => ({
      label: line.label,
      stroke: line.colour,
      width: line.width ?? 2,
      dash: line.dash,
      paths: linear,
      points: { show: false },
      facets: [
        { scale: "x", auto: false },
        { scale: "y", auto: false },
      ],
    })),
  ] as uPlot.Series[];
  const data = [null, ...lines.map((line) => [line.line.x, line.line.y])] as unknown as uPlot.AlignedData;
  return {
    data,
    options: {
      mode: 2,
      series,
      legend: { show: false },
      cursor: { show: false, drag: { x: false, y: false } },
      scales: {
        x: { time: false, auto: false, range: [-xRange, xRange] },
        y: { auto: false, range: [-yRange, yRange] },
      },
      axes: [
        { label: axes.x, labelSize: 20, size: 36 },
        { label: axes.y, labelSize: 20, size: 48 },
      ],
      plugins: [shadesPlugin(lines)],
    },
  };
}
