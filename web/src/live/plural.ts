/** Counted nouns in plain English for the session and report screens (pure; unit-tested). */

/** The noun for `count` things: `singular` for exactly 1 (and −1), else `plural` (default: singular + "s"). */
export function noun(count: number, singular: string, plural: string = `${singular}s`): string {
  return Math.abs(count) === 1 ? singular : plural;
}

/** "1 stride", "0 strides", "3 strides". */
export function counted(count: number, singular: string, plural?: string): string {
  return `${count} ${noun(count, singular, plural)}`;
}
