/** Alarms: filter by state and severity, acknowledge, and who did what and when. */

import "../styles/alarms.css";
import { Fragment } from "preact";
import { useState } from "preact/hooks";
import type { Alarm } from "../api/client";
import { AckDialog } from "../components/dialogs";
import { AlarmStateTag, EmptyState, ErrorPanel, ParamList, SeverityBadge, Spinner, Time } from "../components/ui";
import { useApp } from "../context";
import { formatCount, formatDateTime, formatRelative } from "../lib/format";
import { useNow, useResource } from "../lib/hooks";
import { actuatorHref, href, navigate } from "../lib/router";
import {
  ALARM_STATES,
  ALARM_STATE_LABEL,
  STATUS_GLYPH,
  eventLabel,
  needsAck,
  type AlarmState,
  type Severity,
} from "../lib/status";

const PAGE = 50;
const SEVERITIES: Severity[] = ["alarm", "watch"];

function list<T extends string>(params: URLSearchParams, name: string, allowed: readonly T[]): T[] {
  const got = params.getAll(name).flatMap((s) => s.split(","));
  return allowed.filter((x) => got.includes(x));
}

export function AlarmsPage({ params }: { params: URLSearchParams }) {
  const { api, refreshMs } = useApp();
  const now = useNow(30_000);
  const states = list(params, "state", ALARM_STATES);
  const severities = list(params, "severity", SEVERITIES);
  const actuator = params.get("actuator") ?? "";
  const page = Math.max(1, Number(params.get("page")) || 1);
  const [acking, setAcking] = useState<Alarm | null>(null);
  const [openHistory, setOpenHistory] = useState<Set<number>>(new Set());

  const go = (next: { state?: AlarmState[]; severity?: Severity[]; actuator?: string; page?: number }) => {
    const p = new URLSearchParams();
    const st = next.state ?? states;
    const sv = next.severity ?? severities;
    const ac = next.actuator ?? actuator;
    const pg = next.page ?? 1;
    if (st.length) p.set("state", st.join(","));
    if (sv.length) p.set("severity", sv.join(","));
    if (ac) p.set("actuator", ac);
    if (pg > 1) p.set("page", String(pg));
    navigate(href("/alarms", p));
  };
  const toggle = <T,>(xs: T[], x: T, all: readonly T[]) => all.filter((y) => (y === x ? !xs.includes(y) : xs.includes(y)));

  const query = {
    ...(states.length ? { state: states } : {}),
    ...(severities.length ? { severity: severities } : {}),
    ...(actuator ? { actuator_id: actuator } : {}),
    limit: PAGE,
    offset: (page - 1) * PAGE,
  };
  const key = JSON.stringify(query);
  const alarms = useResource(`alarms:${key}`, (s) => api.listAlarms(query, s), { refreshMs: refreshMs || undefined });
  const data = alarms.data;
  const pages = data ? Math.max(1, Math.ceil(data.count / PAGE)) : 1;
  const filtered = states.length > 0 || severities.length > 0 || actuator !== "";

  return (
    <div class="alarms-page">
      <div class="page-head">
        <div>
          <h1>Alarms</h1>
          <p class="page-sub">
            One alarm per actuator and cause. It stays until someone acknowledges it, even after it returned to normal.
          </p>
        </div>
      </div>

      <div class="toolbar toolbar-wrap">
        <fieldset class="chips">
          <legend class="chips-legend">State</legend>
          {ALARM_STATES.map((s) => (
            <button
              type="button"
              key={s}
              class="chip"
              aria-pressed={states.includes(s)}
              data-testid={`state-${s}`}
              onClick={() => go({ state: toggle(states, s, ALARM_STATES) })}
            >
              {ALARM_STATE_LABEL[s]}
            </button>
          ))}
        </fieldset>
        <fieldset class="chips">
          <legend class="chips-legend">Severity</legend>
          {SEVERITIES.map((s) => (
            <button
              type="button"
              key={s}
              class={`chip chip-${s}`}
              aria-pressed={severities.includes(s)}
              data-testid={`severity-${s}`}
              onClick={() => go({ severity: toggle(severities, s, SEVERITIES) })}
            >
              <span aria-hidden="true">{STATUS_GLYPH[s]}</span> {s === "alarm" ? "Alarm" : "Watch"}
            </button>
          ))}
        </fieldset>
        {actuator && (
          <span class="chip chip-static">
            Actuator {actuator}
            <button type="button" class="chip-x" aria-label={`Show alarms of every actuator, not only ${actuator}`} onClick={() => go({ actuator: "" })}>
              ✕
            </button>
          </span>
        )}
        {filtered && (
          <button type="button" class="btn btn-ghost btn-sm" onClick={() => navigate(href("/alarms"))}>
            Clear filters
          </button>
        )}
      </div>

      {alarms.error && !data && <ErrorPanel error={alarms.error} onRetry={alarms.reload} what="The alarms could not be loaded" />}
      {!data && !alarms.error && <Spinner label="Loading alarms…" />}
      {data && data.count === 0 && (
        <EmptyState title={filtered ? "No alarm matches these filters" : "No alarms"} icon="✓">
          <p>
            {filtered
              ? "Try another state or severity."
              : "No actuator has moved past a watch or alarm threshold. Alarms appear here as soon as one does."}
          </p>
        </EmptyState>
      )}
      {data && data.count > 0 && (
        <>
          <div class="table-wrap">
            <table class="table alarms-table table-cards" data-testid="alarms-table" aria-busy={alarms.loading}>
              <thead>
                <tr>
                  <th scope="col">Severity</th>
                  <th scope="col">Actuator</th>
                  <th scope="col">Cause</th>
                  <th scope="col">State</th>
                  <th scope="col">Raised</th>
                  <th scope="col">Acknowledged</th>
                  <th scope="col">
                    <span class="visually-hidden">Actions</span>
                  </th>
                </tr>
              </thead>
              <tbody>
                {data.data.map((al) => {
                  const open = openHistory.has(al.alarm_id);
                  return (
                    <Fragment key={al.alarm_id}>
                      <tr data-testid="alarm-row" data-alarm={al.alarm_id} data-state={al.state} data-severity={al.severity}>
                        <td data-label="Severity">
                          <SeverityBadge severity={al.severity} />
                        </td>
                        <td data-label="Actuator">
                          <a href={actuatorHref(al.actuator_id)} class="actuator-link">
                            {al.actuator_id}
                          </a>
                        </td>
                        <td class="cell-cause" data-label="Cause">
                          <div>
                            <b>{al.cause}</b> <ParamList params={al.parameters} />
                          </div>
                          <div class="muted small">{al.message}</div>
                        </td>
                        <td data-label="State">
                          <AlarmStateTag state={al.state} />
                          {al.shelved && al.shelved_until && (
                            <div class="muted small" data-testid="shelved" title={al.shelve_reason ?? undefined}>
                              shelved, ends <Time iso={al.shelved_until} text={formatRelative(al.shelved_until, now)} />
                            </div>
                          )}
                          {al.escalation_level > 0 && (
                            <div class="small" data-testid="escalated">
                              escalated ×{al.escalation_level} (not acknowledged)
                            </div>
                          )}
                        </td>
                        <td data-label="Raised">
                          <Time iso={al.raised_at} text={formatRelative(al.raised_at, now)} />
                        </td>
                        <td class="cell-ack" data-label="Acknowledged">
                          {al.acknowledged_by ? (
                            <>
                              <div class="small">{al.acknowledged_by}</div>
                              <div class="muted small">“{al.comment}”</div>
                            </>
                          ) : (
                            <span class="muted">—</span>
                          )}
                        </td>
                        <td class="cell-actions">
                          {needsAck(al.state) && (
                            <button type="button" class="btn btn-primary btn-sm" onClick={() => setAcking(al)} data-testid="ack">
                              Acknowledge…
                            </button>
                          )}
                          <button
                            type="button"
                            class="btn btn-ghost btn-sm"
                            aria-expanded={open}
                            aria-controls={`history-${al.alarm_id}`}
                            data-testid="history"
                            onClick={() =>
                              setOpenHistory((s) => {
                                const n = new Set(s);
                                if (n.has(al.alarm_id)) n.delete(al.alarm_id);
                                else n.add(al.alarm_id);
                                return n;
                              })
                            }
                          >
                            History
                          </button>
                        </td>
                      </tr>
                      {open && (
                        <tr class="history-row" id={`history-${al.alarm_id}`}>
                          <td colSpan={7}>
                            <History alarmId={al.alarm_id} version={al.updated_at} />
                          </td>
                        </tr>
                      )}
                    </Fragment>
                  );
                })}
              </tbody>
            </table>
          </div>
          <nav class="pager" aria-label="Pages of alarms">
            <span class="muted">
              {formatCount(data.count)} alarm{data.count === 1 ? "" : "s"}
            </span>
            {pages > 1 && (
              <div class="pager-buttons">
                <button type="button" class="btn btn-sm" disabled={page <= 1} onClick={() => go({ page: page - 1 })}>
                  ‹ Newer
                </button>
                <span class="pager-page">
                  Page {page} of {pages}
                </span>
                <button type="button" class="btn btn-sm" disabled={page >= pages} onClick={() => go({ page: page + 1 })}>
                  Older ›
                </button>
              </div>
            )}
          </nav>
        </>
      )}
      <AckDialog
        alarm={acking}
        onClose={() => setAcking(null)}
        onDone={(a) => {
          setAcking(null);
          setOpenHistory((s) => new Set(s).add(a.alarm_id));
          alarms.reload();
        }}
      />
    </div>
  );
}

function History({ alarmId, version }: { alarmId: number; version: string }) {
  const { api } = useApp();
  const h = useResource(`history:${alarmId}:${version}`, (s) => api.alarmHistory(alarmId, s));
  if (h.error) return <ErrorPanel error={h.error} compact onRetry={h.reload} />;
  if (!h.data) return <Spinner label="Loading history…" />;
  return (
    <ol class="timeline" data-testid="timeline" aria-label={`History of alarm ${alarmId}`}>
      {h.data.map((e, k) => (
        <li key={k} class={`timeline-item ev-${e.kind}`}>
          <span class="timeline-dot" aria-hidden="true" />
          <div>
            <div>
              <b>{eventLabel(e.kind)}</b> <span class="muted">by {e.actor}</span>
              {typeof e.detail["severity"] === "string" && <span class="muted"> · severity {String(e.detail["severity"])}</span>}
              {stringList(e.detail["parameters"]).length > 0 && (
                <> · <ParamList params={stringList(e.detail["parameters"])} /></>
              )}
            </div>
            {typeof e.detail["comment"] === "string" && <div class="timeline-comment">“{String(e.detail["comment"])}”</div>}
            <div class="muted small">
              <Time iso={e.at} text={formatDateTime(e.at, true)} />
            </div>
          </div>
        </li>
      ))}
    </ol>
  );
}

/** An event detail's list of names (the history's `detail` is free-form JSON): the strings in it. */
function stringList(x: unknown): string[] {
  return Array.isArray(x) ? x.filter((v): v is string => typeof v === "string") : [];
}
