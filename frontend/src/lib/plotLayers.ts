/** What one trend plot draws as uPlot series, built from a `ParamSeries` without touching the DOM
 * (the plot component turns each layer into a uPlot series; the unit tests check the layers). */

import type { ParamSeries } from "./trend";

/** One drawn series: the estimates (solid points), the as-measured values (faint), the temperature
 * (a faint line on its own right-hand axis in degrees C). */
export interface PlotLayer {
  key: "estimate" | "measured" | "temperature";
  label: string;
  /** The y scale it is drawn on: the parameter's, or the temperature's. */
  scale: "y" | "temp";
  values: (number | null)[];
  /** Whether its line joins the values across tests without one (the temperature: a test with
   * none between two with one must not hide them, nor a value between two tests without one). */
  spanGaps: boolean;
}

export interface PlotLayers {
  /** uPlot's columns: the time, then one column per layer, in the order of `layers`. */
  data: (number | null)[][];
  layers: PlotLayer[];
  /** The temperature axis' range [C] when there is a temperature to draw (null: no such axis). */
  temperatureRange: [number, number] | null;
}

/** A range [C] that holds every temperature with a margin (at least 10 K tall, so that a few
 * tests at nearly one temperature do not draw noise as a swing); null when there is none. */
export function temperatureRange(t: (number | null)[]): [number, number] | null {
  let lo = Infinity;
  let hi = -Infinity;
  for (const v of t) {
    if (v === null || !Number.isFinite(v)) continue;
    if (v < lo) lo = v;
    if (v > hi) hi = v;
  }
  if (!Number.isFinite(lo)) return null;
  const mid = (lo + hi) / 2;
  const half = Math.max((hi - lo) / 2, 5) * 1.1;
  return [mid - half, mid + half];
}

/** The layers of one parameter's plot; the temperature only when some test carries one. */
export function plotLayers(s: ParamSeries): PlotLayers {
  const layers: PlotLayer[] = [
    { key: "estimate", label: s.param, scale: "y", values: s.y, spanGaps: false },
    { key: "measured", label: `${s.param} as measured`, scale: "y", values: s.measured, spanGaps: false },
  ];
  const temperatureRangeC = temperatureRange(s.temperature);
  if (temperatureRangeC !== null) {
    layers.push({ key: "temperature", label: "temperature [°C]", scale: "temp", values: s.temperature, spanGaps: true });
  }
  return { data: [s.x, ...layers.map((l) => l.values)], layers, temperatureRange: temperatureRangeC };
}

/** How many tests have a temperature to draw. */
export function temperatureCount(s: ParamSeries): number {
  let n = 0;
  for (const v of s.temperature) if (v !== null && Number.isFinite(v)) n++;
  return n;
}
