/** The trend JSON (columnar, GET /actuators/{id}/trend) -> what the plots draw. */

import type { components } from "../api/schema";
import { formatDateTime, formatNumber, formatPct } from "./format";
import { PARAMS, PARAM_INFO, type Param } from "./params";

type S = components["schemas"];

/** One parameter's columns: value, std [SI], change against the test's baseline and its std [%];
 * ``measured`` and ``measured_change_pct`` as measured at the test's temperature (``value`` and
 * ``change_pct`` are referred to 20 C where the test had one). */
export type TrendParameter = S["TrendParameterPublic"];

export type TrendBaseline = S["TrendBaselinePublic"];

/** The columnar trend of one actuator (GET /actuators/{id}/trend), as the API's schema types it:
 * one entry per test in every column, oldest first; ``temperature_c`` each test's temperature [C]
 * and ``referred`` whether its values are referred to 20 C; ``baseline_source`` whether its change
 * is against its own baseline or its model's (``model_baseline``, while its own forms). */
export type Trend = S["TrendPublic"];

export type TrendMode = "change" | "absolute";

/** A stretch of tests compared with one baseline, and its bands in the plotted unit. */
export interface Segment {
  from: number;
  to: number;
  baselineId: number | null;
  center: number | null;
  watch: [number, number] | null;
  alarm: [number, number] | null;
}

export interface ParamSeries {
  param: Param;
  mode: TrendMode;
  /** Test times [s since epoch]. */
  x: number[];
  /** Plotted value per test (null: refused test or no baseline to compare with). */
  y: (number | null)[];
  /** Whisker ends: y ± one standard deviation. */
  lo: (number | null)[];
  hi: (number | null)[];
  /** Points that will be drawn. */
  points: number;
  segments: Segment[];
  /** Times where the baseline changes (not the first one). */
  baselineChanges: { x: number; baselineId: number | null; reason: string }[];
  /** Indices where a new baseline starts (the trend line is not drawn across them). */
  breaks: number[];
  /** Times of refused tests. */
  refused: number[];
  /** Each test's baseline value in display units (null: none to compare with), for the readout. */
  baseline: (number | null)[];
  /** What each test's baseline is: its own, or its model's fleet baseline while its own forms. */
  baselineSource: ("own" | "model" | null)[];
  /** The display unit of `baseline` (the parameter's, whatever the mode). */
  baselineUnit: string;
  /** Each test's status as assessed then (null: refused or no baseline), for the hover readout. */
  status: (string | null)[];
  /** As measured, for the tests whose plotted value is referred to 20 C (null elsewhere): drawn faint. */
  measured: (number | null)[];
  /** Each test's temperature [C] (null: none). */
  temperature: (number | null)[];
  /** Latest plotted value and its std, for the plot's header. */
  last: { y: number; std: number; x: number } | null;
  /** A y range that holds the data with its whiskers and the alarm band. */
  range: [number, number];
  unit: string;
}

export function times(trend: Trend): number[] {
  return trend.t.map((s) => Date.parse(s) / 1000);
}

/** Index ranges of consecutive tests with the same baseline. */
export function baselineRuns(ids: (number | null)[]): { start: number; end: number; id: number | null }[] {
  const runs: { start: number; end: number; id: number | null }[] = [];
  for (let i = 0; i < ids.length; i++) {
    const id = ids[i] ?? null;
    const last = runs[runs.length - 1];
    if (last && last.id === id) last.end = i;
    else runs.push({ start: i, end: i, id });
  }
  return runs;
}

/** One parameter's series in % change against baseline, or in absolute display units. */
export function paramSeries(trend: Trend, param: Param, mode: TrendMode, x: number[] = times(trend)): ParamSeries {
  const col = trend.parameters[param];
  const n = trend.t.length;
  const info = PARAM_INFO[param];
  const y: (number | null)[] = new Array(n);
  const lo: (number | null)[] = new Array(n);
  const hi: (number | null)[] = new Array(n);
  let points = 0;
  let last: ParamSeries["last"] = null;
  let ymin = Infinity;
  let ymax = -Infinity;
  const values = mode === "change" ? col?.change_pct : col?.value;
  const stds = mode === "change" ? col?.std_pct : col?.std;
  const scale = mode === "change" ? 1 : info.scale;
  const measuredCol = mode === "change" ? col?.measured_change_pct : col?.measured;
  const measured: (number | null)[] = new Array(n).fill(null);
  for (let i = 0; i < n; i++) {
    const m = measuredCol?.[i];
    if (trend.referred?.[i] && trend.accepted[i] && m !== null && m !== undefined && Number.isFinite(m)) {
      measured[i] = m * scale;
      if (m * scale < ymin) ymin = m * scale;
      if (m * scale > ymax) ymax = m * scale;
    }
  }
  for (let i = 0; i < n; i++) {
    const v = values?.[i];
    const s = stds?.[i];
    if (v === null || v === undefined || !Number.isFinite(v) || !trend.accepted[i]) {
      y[i] = lo[i] = hi[i] = null;
      continue;
    }
    const yv = v * scale;
    const sv = s === null || s === undefined || !Number.isFinite(s) ? 0 : s * scale;
    y[i] = yv;
    lo[i] = yv - sv;
    hi[i] = yv + sv;
    if (yv - sv < ymin) ymin = yv - sv;
    if (yv + sv > ymax) ymax = yv + sv;
    points++;
    last = { y: yv, std: sv, x: x[i] };
  }
  const watchPct = trend.thresholds.watch_pct[param];
  const alarmPct = trend.thresholds.alarm_pct[param];
  const byId = new Map(trend.baselines.map((b) => [b.baseline_id, b]));
  // While its own baseline forms, a unit of a known model is compared with its model's.
  const modelRef = (i: number) =>
    trend.baseline_source?.[i] === "model" ? (trend.model_baseline?.[param] ?? undefined) : undefined;
  const runs = baselineRuns(trend.baseline_id);
  // Where one baseline hands over to the next: mid-way between their tests.
  const edge = (start: number) => (start === 0 ? x[0] : (x[start - 1] + x[start]) / 2);
  const segments: Segment[] = runs.map((r, k) => {
    const from = edge(r.start);
    const to = k + 1 < runs.length ? edge(runs[k + 1].start) : x[r.end];
    if (mode === "change") {
      return {
        from,
        to,
        baselineId: r.id,
        center: 0,
        watch: watchPct !== undefined ? [-watchPct, watchPct] : null,
        alarm: alarmPct !== undefined ? [-alarmPct, alarmPct] : null,
      };
    }
    const ref = r.id !== null ? (byId.get(r.id)?.parameters?.[param] ?? modelRef(r.start)) : undefined;
    if (ref === undefined || ref === null) {
      return { from, to, baselineId: r.id, center: null, watch: null, alarm: null };
    }
    const c = ref * scale;
    const band = (pct: number | undefined): [number, number] | null =>
      pct === undefined ? null : [c * (1 - pct / 100), c * (1 + pct / 100)];
    return { from, to, baselineId: r.id, center: c, watch: band(watchPct), alarm: band(alarmPct) };
  });
  // Keep the alarm band in view (the context of every point), without squashing large changes.
  for (const s of segments) {
    const band = s.alarm ?? s.watch;
    if (band) {
      const pad = (band[1] - band[0]) * 0.1;
      ymin = Math.min(ymin, band[0] - pad);
      ymax = Math.max(ymax, band[1] + pad);
    }
  }
  if (!Number.isFinite(ymin) || !Number.isFinite(ymax)) {
    [ymin, ymax] = mode === "change" ? [-1, 1] : [0, 1];
  } else if (ymin === ymax) {
    [ymin, ymax] = [ymin - 1, ymax + 1];
  }
  const baselineChanges = runs.slice(1).map((r) => ({
    x: edge(r.start),
    baselineId: r.id,
    reason: (r.id !== null && byId.get(r.id)?.reason) || "new baseline",
  }));
  const refused: number[] = [];
  for (let i = 0; i < n; i++) if (!trend.accepted[i]) refused.push(x[i]);
  const baseline = trend.baseline_id.map((id, i) => {
    const v = id === null ? undefined : (byId.get(id)?.parameters?.[param] ?? modelRef(i));
    return v === undefined || v === null ? null : v * info.scale;
  });
  const baselineSource = trend.baseline_id.map((_, i) => trend.baseline_source?.[i] ?? null);
  return {
    param,
    mode,
    x,
    y,
    lo,
    hi,
    points,
    segments,
    baselineChanges,
    breaks: runs.slice(1).map((r) => r.start),
    refused,
    baseline,
    baselineSource,
    baselineUnit: info.displayUnit,
    status: trend.status_at_test ?? new Array(n).fill(null),
    measured,
    temperature: trend.temperature_c ?? new Array(n).fill(null),
    last,
    range: [ymin, ymax],
    unit: mode === "change" ? "%" : info.displayUnit,
  };
}

/** All six series, sharing one time column. */
export function allSeries(trend: Trend, mode: TrendMode): ParamSeries[] {
  const x = times(trend);
  return PARAMS.map((p) => paramSeries(trend, p, mode, x));
}

/** How many trend points each parameter has (accepted tests with a value to plot). */
export function pointCounts(trend: Trend, mode: TrendMode = "change"): Record<Param, number> {
  const out = {} as Record<Param, number>;
  for (const s of allSeries(trend, mode)) out[s.param] = s.points;
  return out;
}

/** The plotted point nearest to index `i` in time (the cursor's index may fall on a refused test
 * or one without a value, e.g. among the newest tests): its index, or null if none is plotted. */
export function nearestPoint(x: number[], y: (number | null)[], i: number): number | null {
  if (i < 0 || i >= x.length) return null;
  if (y[i] !== null) return i;
  let lo = i - 1;
  let hi = i + 1;
  while (lo >= 0 && y[lo] === null) lo--;
  while (hi < x.length && y[hi] === null) hi++;
  const left = lo >= 0 ? lo : null;
  const right = hi < x.length ? hi : null;
  if (left === null) return right;
  if (right === null) return left;
  return x[i] - x[left] <= x[right] - x[i] ? left : right;
}

/** The hover readout of point `i`: its time, value ± std, the baseline it is against, its status. */
export function readoutText(s: ParamSeries, i: number): string {
  const y = s.y[i] as number;
  const sd = (s.hi[i] as number) - y;
  // One decimal like the plot's header.
  const value =
    s.mode === "change"
      ? `${formatPct(y, 1)} ± ${formatPct(sd, 1, false)}`
      : `${formatNumber(y, 4)} ± ${formatNumber(sd, 2)} ${s.unit}`;
  const b = s.baseline[i];
  const against =
    b === null
      ? "no baseline"
      : `${s.baselineSource[i] === "model" ? "model's fleet baseline" : "baseline"} ${formatNumber(b, 4)} ${s.baselineUnit}`;
  const status = s.status[i];
  const t = s.temperature[i];
  const m = s.measured[i];
  const thermal =
    t === null || t === undefined
      ? ""
      : ` · at ${formatNumber(t, 3)} °C` +
        (m === null ? "" : `, referred to 20 °C (as measured ${s.mode === "change" ? formatPct(m, 1) : formatNumber(m, 4)})`);
  return `${formatDateTime(new Date(s.x[i] * 1000).toISOString())}: ${value}${thermal} · ${against}${status ? ` · ${status === "unknown" ? "no baseline yet" : status}` : ""}`;
}
