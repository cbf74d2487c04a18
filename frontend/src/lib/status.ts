/** Health statuses and alarm states: order, words and glyphs (status never by colour alone). */

import type { components } from "../api/schema";

export type Status = "ok" | "watch" | "alarm" | "unknown";
export type AlarmState = "active_unacknowledged" | "active_acknowledged" | "cleared_unacknowledged" | "cleared";
export type Severity = "watch" | "alarm";

export const STATUSES: readonly Status[] = ["alarm", "watch", "unknown", "ok"];

/** The fleet list's health order: alarms first, then watch, then no baseline yet, then ok. */
export const STATUS_RANK: Record<Status, number> = { alarm: 0, watch: 1, unknown: 2, ok: 3 };

export const STATUS_LABEL: Record<Status, string> = {
  ok: "OK",
  watch: "Watch",
  alarm: "Alarm",
  unknown: "No baseline",
};

export const STATUS_HINT: Record<Status, string> = {
  ok: "every parameter within its watch threshold",
  watch: "a parameter has moved past its watch threshold",
  alarm: "a parameter has moved past its alarm threshold",
  unknown: "the baseline is still forming from the first accepted tests",
};

/** A shape per status, so colour is never the only cue. */
export const STATUS_GLYPH: Record<Status, string> = { ok: "●", watch: "◆", alarm: "▲", unknown: "○" };

export function isStatus(s: unknown): s is Status {
  return s === "ok" || s === "watch" || s === "alarm" || s === "unknown";
}

interface Rankable {
  status: Status;
  worst_change_pct?: number | null;
  actuator_id: string;
}

/** Health order, as the API's default sort: status, then the largest change first, then id. */
export function compareHealth(a: Rankable, b: Rankable): number {
  const r = STATUS_RANK[a.status] - STATUS_RANK[b.status];
  if (r) return r;
  const wa = a.worst_change_pct ?? -Infinity;
  const wb = b.worst_change_pct ?? -Infinity;
  if (wa !== wb) return wb - wa;
  return a.actuator_id < b.actuator_id ? -1 : a.actuator_id > b.actuator_id ? 1 : 0;
}

/** The worse of two statuses. */
export function worse(a: Status, b: Status): Status {
  return STATUS_RANK[a] <= STATUS_RANK[b] ? a : b;
}

export const ALARM_STATES: readonly AlarmState[] = [
  "active_unacknowledged",
  "active_acknowledged",
  "cleared_unacknowledged",
  "cleared",
];

export const ALARM_STATE_LABEL: Record<AlarmState, string> = {
  active_unacknowledged: "Active, unacknowledged",
  active_acknowledged: "Active, acknowledged",
  cleared_unacknowledged: "Returned to normal, unacknowledged",
  cleared: "Closed",
};

export const ALARM_STATE_SHORT: Record<AlarmState, string> = {
  active_unacknowledged: "Active · unacknowledged",
  active_acknowledged: "Active · acknowledged",
  cleared_unacknowledged: "Normal · unacknowledged",
  cleared: "Closed",
};

/** Whether an alarm in this state waits for someone to acknowledge it. */
export function needsAck(state: AlarmState): boolean {
  return state === "active_unacknowledged" || state === "cleared_unacknowledged";
}

/** Attention order for alarms: active unacknowledged first, closed last. */
export const ALARM_STATE_RANK: Record<AlarmState, number> = {
  active_unacknowledged: 0,
  cleared_unacknowledged: 1,
  active_acknowledged: 2,
  cleared: 3,
};

export const FAULT_LABEL: Record<string, string> = {
  friction: "friction rising",
  winding: "winding degrading",
  magnet: "magnet weakening",
  inertia: "inertia changed",
};

export function faultLabel(fault: string | null | undefined): string {
  if (!fault) return "";
  return FAULT_LABEL[fault] ?? fault;
}

export const EVENT_LABEL: Record<string, string> = {
  raised: "Raised",
  reactivated: "Active again",
  escalated: "Escalated",
  updated: "Updated",
  acknowledged: "Acknowledged",
  returned_to_normal: "Returned to normal",
  cleared: "Closed",
};

export function eventLabel(kind: string): string {
  return EVENT_LABEL[kind] ?? kind.replace(/_/g, " ").replace(/^./, (c) => c.toUpperCase());
}

/** One parameter's health as of a test (a test's `health.parameters[p]`). */
/** One parameter of a test's assessment (the API's `ParameterHealthPublic`). */
export type ParamHealth = components["schemas"]["ParameterHealthPublic"];

/** Why a parameter has its level, in words: the change against its thresholds and how much of
 * the evidence the watch/alarm detector needs it has gathered (CUSUM over its decision interval). */
export function whyLevel(p: string, h: ParamHealth, watchPct: number, alarmPct: number, cusumH = 5): string {
  const ch = `${h.change_pct >= 0 ? "+" : "−"}${Math.abs(h.change_pct).toFixed(1)} %`;
  const up = h.change_pct >= 0;
  const evidence = (name: "watch" | "alarm") =>
    Math.round((100 * Math.max(h.cusum[`${up ? "up" : "down"}_${name}`] ?? 0, 0)) / cusumH);
  if (h.level === "alarm") return `${p} ${ch}: past its ±${alarmPct} % alarm threshold with confidence.`;
  if (h.level === "watch") {
    const beyond = Math.abs(h.change_pct) > alarmPct ? `, beyond ±${alarmPct} % but not yet significantly (alarm evidence ${evidence("alarm")} %)` : "";
    return `${p} ${ch}: past its ±${watchPct} % watch threshold with confidence${beyond}.`;
  }
  if (Math.abs(h.change_pct) > watchPct)
    return `${p} ${ch}: beyond its ±${watchPct} % watch threshold but within its uncertainty (±${h.std_pct.toFixed(1)} %): watch evidence at ${evidence("watch")} % of what a watch needs.`;
  return `${p} ${ch}: within its ±${watchPct} % watch band (watch evidence ${evidence("watch")} %).`;
}

/** The parameters worth a word in "why this status": those not ok or past half their watch
 * threshold, else the one nearest its threshold; only parameters the test assessed (a
 * current-driven test has D and J only), none when it assessed none. */
export function whyParams(
  per: Partial<Record<string, ParamHealth>>,
  params: readonly string[],
  watchPct: Record<string, number>,
): string[] {
  const assessed = params.filter((p) => per[p] !== undefined && watchPct[p] !== undefined);
  const ratio = (p: string) => Math.abs(per[p]!.change_pct) / watchPct[p];
  const shown = assessed.filter((p) => per[p]!.level !== "ok" || ratio(p) >= 0.5);
  if (shown.length || !assessed.length) return shown;
  return [assessed.reduce((x, y) => (ratio(y) > ratio(x) ? y : x))];
}
