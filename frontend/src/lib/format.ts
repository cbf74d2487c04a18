/** Formatting of numbers, times and durations for people: one place, tested. */

import type { components } from "../api/schema";
import { PARAM_INFO, type Param } from "./params";

const MINUS = "\u2212";
const THIN = "\u202f"; // narrow no-break space between a number and its unit

const counts = new Intl.NumberFormat("en-GB");

/** 10000 -> "10,000". */
export function formatCount(n: number): string {
  return counts.format(n);
}

/** A signed percentage: 29.98 -> "+30.0 %", -2.04 -> "−2.0 %", null -> "—". */
export function formatPct(x: number | null | undefined, digits = 1, signed = true): string {
  if (x === null || x === undefined || !Number.isFinite(x)) return "—";
  const r = Number(x.toFixed(digits));
  const abs = Math.abs(r).toFixed(digits);
  const sign = r > 0 ? (signed ? "+" : "") : r < 0 ? MINUS : "";
  return `${sign}${abs}${THIN}%`;
}

/** A number with a fixed count of significant digits, minus sign typeset: -0.00123 -> "−0.00123". */
export function formatNumber(x: number | null | undefined, significant = 4): string {
  if (x === null || x === undefined || !Number.isFinite(x)) return "—";
  if (x === 0) return "0";
  const abs = Math.abs(x);
  let s: string;
  if (abs >= 1e6 || abs < 1e-3) s = x.toExponential(significant - 1).replace("e+", "e");
  else s = Number(x.toPrecision(significant)).toString();
  return s.replace(/-/g, MINUS);
}

/** A parameter's SI value in its display unit: ("L", 0.00125) -> "1.250 mH". */
export function formatParam(p: Param, si: number | null | undefined, significant = 4): string {
  if (si === null || si === undefined || !Number.isFinite(si)) return "—";
  const info = PARAM_INFO[p];
  const v = si * info.scale;
  const digits = Math.max(0, significant - 1 - Math.floor(Math.log10(Math.abs(v) || 1)));
  return `${v.toFixed(Math.min(digits, 8)).replace("-", MINUS)}${THIN}${info.displayUnit}`;
}

const MONTHS = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"];
const pad = (n: number) => String(n).padStart(2, "0");

/** An instant in UTC, the fleet's common clock: "24 Sep 2026 06:00 UTC". */
export function formatDateTime(iso: string | null | undefined, seconds = false): string {
  if (!iso) return "—";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return "—";
  const time = `${pad(d.getUTCHours())}:${pad(d.getUTCMinutes())}${seconds ? `:${pad(d.getUTCSeconds())}` : ""}`;
  return `${d.getUTCDate()} ${MONTHS[d.getUTCMonth()]} ${d.getUTCFullYear()} ${time} UTC`;
}

/** A date only: "24 Sep 2026". */
export function formatDate(iso: string | number | null | undefined): string {
  if (iso === null || iso === undefined) return "—";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return "—";
  return `${d.getUTCDate()} ${MONTHS[d.getUTCMonth()]} ${d.getUTCFullYear()}`;
}

/** How long ago, for lists: "just now", "5 min ago", "3 h ago", "12 d ago", then the date. */
export function formatRelative(iso: string | null | undefined, now: number = Date.now()): string {
  if (!iso) return "never";
  const t = Date.parse(iso);
  if (Number.isNaN(t)) return "—";
  const s = (now - t) / 1000;
  if (s < -60) return `in ${formatDuration(-s)}`;
  if (s < 60) return "just now";
  if (s < 3600) return `${Math.floor(s / 60)} min ago`;
  if (s < 86400) return `${Math.floor(s / 3600)} h ago`;
  if (s < 60 * 86400) return `${Math.floor(s / 86400)} d ago`;
  return formatDate(iso);
}

/** A duration in the unit that reads best: 90 -> "2 min", 7200 -> "2.0 h", 3.2e5 -> "3.7 d". */
export function formatDuration(seconds: number): string {
  if (!Number.isFinite(seconds)) return "—";
  const s = Math.max(0, seconds);
  if (s < 60) return `${Math.round(s)}${THIN}s`;
  if (s < 3600) return `${Math.round(s / 60)}${THIN}min`;
  if (s < 86400) return `${(s / 3600).toFixed(1)}${THIN}h`;
  if (s < 14 * 86400) return `${(s / 86400).toFixed(1)}${THIN}d`;
  if (s < 365 * 86400) return `${(s / (7 * 86400)).toFixed(1)}${THIN}wk`;
  return `${(s / (365.25 * 86400)).toFixed(1)}${THIN}yr`;
}

/** A time-to-alarm projection (the API's `TimeToAlarmPublic`; null fields are absent ones). */
export interface TimeToAlarm {
  parameter?: string | null;
  seconds: number;
  low_s?: number | null;
  high_s?: number | null;
  confidence?: number | null;
}

/** The pieces of a time-to-alarm projection: "3.7 d", " (2.6–5.0 d)", " · L". */
export function timeToAlarmParts(tta: TimeToAlarm | null | undefined): { main: string; range: string; param: string } | null {
  if (!tta || !Number.isFinite(tta.seconds)) return null;
  const param = tta.parameter ? ` · ${tta.parameter}` : "";
  if (tta.seconds <= 0) return { main: "at threshold", range: "", param };
  const main = formatDuration(tta.seconds);
  let range = "";
  if (tta.low_s !== undefined && tta.low_s !== null && tta.high_s !== undefined && tta.high_s !== null && Number.isFinite(tta.high_s)) {
    const [lo, hi] = [formatDuration(tta.low_s), formatDuration(tta.high_s)];
    const unit = (x: string) => x.split(THIN)[1];
    range = ` (${unit(lo) === unit(hi) ? `${lo.split(THIN)[0]}–${hi}` : `${lo}–${hi}`})`;
  }
  return { main, range, param };
}

/** A time-to-alarm projection: "3.7 d (2.6–5.0 d) · L", or "at threshold" when already crossed. */
export function formatTimeToAlarm(tta: TimeToAlarm | null | undefined, withParameter = true): string {
  const p = timeToAlarmParts(tta);
  if (!p) return "—";
  return `${p.main}${p.range}${withParameter ? p.param : ""}`;
}

/** The signed % change of the latest estimate against the baseline, from an actuator's fields. */
export function signedChange(
  latest: Record<string, number> | undefined | null,
  baseline: Record<string, number> | undefined | null,
  p: string | null | undefined,
): number | null {
  if (!p || !latest || !baseline) return null;
  const v = latest[p];
  const b = baseline[p];
  if (v === undefined || b === undefined || !b) return null;
  return (100 * (v - b)) / b;
}

/** "ema_ma_AbCdEf…" -> "ema_ma_AbCd…": a key shown without giving it away. */
export function maskKey(key: string): string {
  return key.length <= 12 ? key : `${key.slice(0, 11)}…`;
}

/** The API's forecast of a parameter or an actuator (GET /actuators/{id}: `forecast`). */
/** When a parameter reaches its alarm threshold, or why that cannot be said yet (the API's type). */
export type Forecast = components["schemas"]["ForecastPublic"];

/** The clock of the tests' times (GET /fleet/clock): the demo's runs a day a minute. */
export type Clock = components["schemas"]["ClockPublic"];

const SHORT: Record<Forecast["state"], string> = {
  estimate: "",
  alarm: "at alarm",
  not_significant: "no significant trend",
  improving: "improving",
  too_few_tests: "too few tests",
  no_baseline: "no baseline yet",
};

/** A forecast in words: `main` for a tile or a table cell ("3.7 d (2.6–5.0 d) · D", "improving · D"),
 * `reason` the why ("trend not significant after 20 tests"), `service` the estimate in service
 * time when the clock is a demo's ("≈ 37 d of service"). */
export function forecastText(
  f: Forecast | null | undefined,
  clock?: Clock | null,
  withParameter = true,
): { main: string; reason: string; service: string } {
  if (!f) return { main: "—", reason: "", service: "" };
  const param = withParameter && f.parameter ? ` · ${f.parameter}` : "";
  if (f.state === "estimate" && f.seconds !== null && f.seconds !== undefined) {
    const main = formatTimeToAlarm(
      { seconds: f.seconds, low_s: f.low_s ?? undefined, high_s: f.high_s ?? undefined, parameter: f.parameter ?? undefined },
      withParameter,
    );
    const service = clock && clock.demo && f.seconds > 0 ? `≈ ${formatDuration(f.seconds * clock.rate)} of service` : "";
    return { main, reason: f.reason, service };
  }
  return { main: `${SHORT[f.state] || f.state}${param}`, reason: f.reason, service: "" };
}
