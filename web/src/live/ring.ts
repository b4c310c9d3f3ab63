/**
 * `SampleRing`: a preallocated ring of time-stamped rows (device time in s, a fixed set of numeric columns).
 *
 * Storage is column-major `Float64Array`s allocated once; pushing a row writes into them and never allocates.
 * NaN marks "no value": a missing column, or a whole break row (`pushBreak`) that tells a chart not to join
 * the samples on either side. `copyWindow` unrolls the newest rows into caller-owned plain arrays (NaN → null,
 * which is what uPlot treats as a gap), so a draw loop can reuse the same output arrays every frame.
 */

export class SampleRing {
  readonly capacity: number;
  readonly width: number;
  private readonly times: Float64Array;
  private readonly columns: Float64Array;
  private head = 0;
  private size = 0;

  /**
   * @param capacity rows kept; the oldest is overwritten once full.
   * @param width numeric columns per row (time not counted).
   */
  constructor(capacity: number, width: number) {
    if (!Number.isInteger(capacity) || capacity < 2) throw new RangeError(`capacity must be an integer ≥ 2, got ${capacity}`);
    if (!Number.isInteger(width) || width < 1) throw new RangeError(`width must be an integer ≥ 1, got ${width}`);
    this.capacity = capacity;
    this.width = width;
    this.times = new Float64Array(capacity);
    this.columns = new Float64Array(capacity * width);
  }

  /** Rows held now. */
  get length(): number {
    return this.size;
  }

  /** Appends a row at device time `tS`; `values[i]` null/undefined/non-finite is stored as NaN. */
  push(tS: number, values: ArrayLike<number | null | undefined>): void {
    const slot = this.head;
    this.times[slot] = tS;
    const cap = this.capacity;
    for (let c = 0; c < this.width; c++) {
      const v = values[c];
      this.columns[c * cap + slot] = typeof v === "number" && Number.isFinite(v) ? v : NaN;
    }
    this.advance();
  }

  /** Appends a break row at `tS` (every column NaN): a line must not be drawn across it. */
  pushBreak(tS: number): void {
    const slot = this.head;
    this.times[slot] = tS;
    const cap = this.capacity;
    for (let c = 0; c < this.width; c++) this.columns[c * cap + slot] = NaN;
    this.advance();
  }

  private advance(): void {
    this.head = (this.head + 1) % this.capacity;
    if (this.size < this.capacity) this.size++;
  }

  clear(): void {
    this.head = 0;
    this.size = 0;
  }

  private slot(index: number): number {
    return (this.head - this.size + index + this.capacity) % this.capacity;
  }

  /** Time of row `index` (0 = oldest held, length-1 = newest), in s. */
  timeAt(index: number): number {
    return this.times[this.slot(index)]!;
  }

  /** Column `column` of row `index` (NaN: no value). */
  valueAt(index: number, column: number): number {
    return this.columns[column * this.capacity + this.slot(index)]!;
  }

  /** Whether row `index` is a break row. */
  isBreak(index: number): boolean {
    const slot = this.slot(index);
    for (let c = 0; c < this.width; c++) if (!Number.isNaN(this.columns[c * this.capacity + slot]!)) return false;
    return true;
  }

  /** Newest row's time, NaN when empty. */
  newestTime(): number {
    return this.size === 0 ? NaN : this.timeAt(this.size - 1);
  }

  /** Index of the first row with time ≥ `tS` (binary search; times are kept increasing), `length` if none. */
  firstIndexAtOrAfter(tS: number): number {
    let low = 0;
    let high = this.size;
    while (low < high) {
      const mid = (low + high) >>> 1;
      if (this.timeAt(mid) < tS) low = mid + 1;
      else high = mid;
    }
    return low;
  }

  /**
   * Unrolls the rows with time ≥ `fromS` into `outX` (time − `offsetS`: 0 keeps device time, the newest
   * time gives "seconds before now") and `outYs[k]` (column `columns[k]` times `scale[k]`), NaN as null,
   * and sets the arrays' lengths to the count written. Returns that count. `extent`, when given, receives
   * the smallest and largest value written to any `outYs` (±Infinity when none).
   *
   * The output arrays are the caller's and reused frame after frame: in steady state (the window holding
   * about the same number of rows) nothing is allocated.
   */
  copyWindow(
    fromS: number,
    columns: readonly number[],
    scale: readonly number[],
    outX: number[],
    outYs: (number | null)[][],
    offsetS = 0,
    extent?: ValueExtent,
  ): number {
    if (outYs.length !== columns.length || scale.length !== columns.length) {
      throw new RangeError(`${columns.length} columns need as many scales and output arrays`);
    }
    const start = this.firstIndexAtOrAfter(fromS);
    const n = this.size - start;
    const cap = this.capacity;
    let low = Infinity;
    let high = -Infinity;
    const first = n > 0 ? this.slot(start) : 0;
    for (let k = 0; k < columns.length; k++) {
      const out = outYs[k]!;
      const base = columns[k]! * cap;
      const factor = scale[k]!;
      for (let i = 0, slot = first; i < n; i++, slot = slot + 1 === cap ? 0 : slot + 1) {
        const v = this.columns[base + slot]!;
        if (Number.isNaN(v)) {
          out[i] = null;
          continue;
        }
        const y = v * factor;
        out[i] = y;
        if (y < low) low = y;
        if (y > high) high = y;
      }
      out.length = n;
    }
    for (let i = 0, slot = first; i < n; i++, slot = slot + 1 === cap ? 0 : slot + 1) outX[i] = this.times[slot]! - offsetS;
    outX.length = n;
    if (extent) {
      extent.min = low;
      extent.max = high;
    }
    return n;
  }
}

/** Smallest and largest of a set of values (`copyWindow`'s `extent`). */
export interface ValueExtent {
  min: number;
  max: number;
}
