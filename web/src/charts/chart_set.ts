/**
 * The uPlot charts of one screen: each sized to its container's width (and kept so when the window
 * resizes), all destroyed together when the screen goes.
 */
import uPlot from "uplot";

export class ChartSet {
  private readonly charts: uPlot[] = [];
  private readonly observers: ResizeObserver[] = [];

  /** A chart in `container`, `height` px tall and as wide as the container. */
  add(container: HTMLElement, options: Omit<uPlot.Options, "width" | "height">, data: uPlot.AlignedData, height: number): uPlot {
    const width = () => Math.max(200, Math.floor(container.clientWidth || 300));
    const chart = new uPlot({ ...options, width: width(), height } as uPlot.Options, data, container);
    this.charts.push(chart);
    if (typeof ResizeObserver !== "undefined") {
      let last = width();
      const observer = new ResizeObserver(() => {
        const now = width();
        if (now !== last) {
          last = now;
          chart.setSize({ width: now, height });
        }
      });
      observer.observe(container);
      this.observers.push(observer);
    }
    return chart;
  }

  destroy(): void {
    for (const observer of this.observers.splice(0)) observer.disconnect();
    for (const chart of this.charts.splice(0)) chart.destroy();
  }
}
