/** The time window of the trend plots: a preset (the last day, week or month of tests, or all of
 * them) or a window dragged on a plot, kept in the URL as `range=`.
 *
 * Presets end at the newest test, not at the wall clock: a trend's times are in its own clock (the
 * demo's runs a day a minute), and an actuator whose last test is a month old should still show
 * its last day of tests under "day". */

export const PRESETS = [
  { key: "day", label: "Day", seconds: 86_400 },
  { key: "week", label: "Week", seconds: 7 * 86_400 },
  { key: "month", label: "Month", seconds: 30 * 86_400 },
  { key: "all", label: "All", seconds: null },
] as const;

export type Preset = (typeof PRESETS)[number]["key"];

/** What the URL says: a preset, or a dragged window [s since epoch]. */
export type RangeChoice = { preset: Preset } | { from: number; to: number };

/** A zoom narrower than this is taken as a click, not a drag [s]. */
export const MIN_ZOOM_S = 60;

/** `range=` of the URL -> the choice (anything unreadable is "all"). */
export function parseRange(text: string | null | undefined): RangeChoice {
  if (!text) return { preset: "all" };
  const preset = PRESETS.find((p) => p.key === text);
  if (preset) return { preset: preset.key };
  const m = /^(\d{1,12})-(\d{1,12})$/.exec(text);
  if (m) {
    const from = Number(m[1]);
    const to = Number(m[2]);
    if (to - from >= MIN_ZOOM_S) return { from, to };
  }
  return { preset: "all" };
}

/** The choice -> `range=` of the URL (null for "all", the default). */
export function formatRange(c: RangeChoice): string | null {
  if ("preset" in c) return c.preset === "all" ? null : c.preset;
  return `${Math.floor(c.from)}-${Math.ceil(c.to)}`;
}

/** Every test with a margin on both sides (2 % of the span, at least an hour) [s]. */
export function fullWindow(x: number[]): [number, number] {
  if (x.length === 0) return [0, 1];
  const lo = x[0];
  const hi = x[x.length - 1];
  const pad = Math.max((hi - lo) * 0.02, 3600);
  return [lo - pad, hi + pad];
}

/** The window a choice shows over tests at times `x` (sorted, s since epoch) [s]. */
export function windowOf(c: RangeChoice, x: number[]): [number, number] {
  if (!("preset" in c)) return [c.from, c.to];
  const span = PRESETS.find((p) => p.key === c.preset)?.seconds ?? null;
  const all = fullWindow(x);
  if (span === null || x.length === 0) return all;
  const last = x[x.length - 1];
  const lo = last - span;
  // A preset longer than the history is the whole history.
  if (lo <= x[0]) return all;
  return [lo, last + span * 0.02];
}

/** How many of the points lie in the window (a null y is not drawn). */
export function countInWindow(x: number[], y: (number | null)[], lo: number, hi: number): number {
  let n = 0;
  for (let i = 0; i < x.length; i++) if (y[i] !== null && y[i] !== undefined && x[i] >= lo && x[i] <= hi) n++;
  return n;
}
