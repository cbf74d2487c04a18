/** One actuator: health, trend small multiples (Figs. 10/11), the latest fit (Fig. 9), tests, alarms. */

import type { JSX } from "preact";
import { useCallback, useEffect, useMemo, useRef, useState } from "preact/hooks";
import { asApiError, type Actuator, type Alarm, type ApiError, type TestRequest, type TestRun } from "../api/client";
import { AckDialog, RebaselineDialog } from "../components/dialogs";
import { SignalPlot, TrendPlot, type SignalLine } from "../components/plots";
import { AlarmStateTag, EmptyState, ErrorPanel, ExportButtons, ParamList, SeverityBadge, Spinner, StatusBadge, Time } from "../components/ui";
import { useApp } from "../context";
import { roleMay } from "../lib/auth";
import {
  formatCount,
  formatDateTime,
  formatParam,
  formatPct,
  formatRelative,
  forecastText,
  signedChange,
  type Clock,
  type Forecast,
} from "../lib/format";
import { useNow, useResource } from "../lib/hooks";
import { PARAMS, PARAM_INFO } from "../lib/params";
import { href, replaceHash } from "../lib/router";
import { rerunLink } from "../lib/settings";
import { ALARM_STATE_RANK, faultLabel, needsAck, STATUS_HINT, whyLevel, type ParamHealth } from "../lib/status";
import { VersionNotice } from "../components/versions";
import { allSeries, type Trend, type TrendMode } from "../lib/trend";

const TESTS_PAGE = 15;

export function ActuatorPage({
  id,
  params,
  onRerunSettings,
}: {
  id: string;
  params: URLSearchParams;
  onRerunSettings: () => void;
}) {
  const { api, refreshMs } = useApp();
  const slow = refreshMs ? Math.max(refreshMs, 30_000) : undefined;
  const mode: TrendMode = params.get("mode") === "absolute" ? "absolute" : "change";
  const testsPage = Math.max(1, Number(params.get("tp")) || 1);
  const selectedTest = params.get("test");
  const setParam = (k: string, v: string | null) => {
    const p = new URLSearchParams(params);
    if (v === null) p.delete(k);
    else p.set(k, v);
    replaceHash(href(`/actuators/${encodeURIComponent(id)}`, p));
  };

  const actuator = useResource(`a:${id}`, (s) => api.getActuator(id, s), { refreshMs: slow });
  const trend = useResource(`trend:${id}`, (s) => api.trend(id, 1000, s), { refreshMs: slow && 2 * slow });
  const alarms = useResource(`alarms:${id}`, (s) => api.listAlarms({ actuator_id: id, limit: 100 }, s), { refreshMs: slow });
  // What is below the fold waits for the trend, so that the plots come first.
  const trendSettled = trend.data !== undefined || trend.error !== undefined;
  const tests = useResource(
    `tests:${id}:${testsPage}`,
    (s) => api.listTests(id, { limit: TESTS_PAGE, offset: (testsPage - 1) * TESTS_PAGE }, s),
    { enabled: trendSettled },
  );
  const reloadAll = () => {
    actuator.reload();
    trend.reload();
    alarms.reload();
    tests.reload();
  };

  // Only this actuator's data: the page is keyed by id (app.tsx), and a load for another id that
  // is still on screen (or failed) never lends its heading, status or buttons to this one.
  const own = actuator.dataKey === `a:${id}` ? actuator.data : undefined;
  if (actuator.error && !own) {
    return (
      <div>
        <Breadcrumb id={id} />
        <ErrorPanel error={actuator.error} onRetry={actuator.reload} what={`Actuator ${id}`} />
      </div>
    );
  }
  if (!own)
    return (
      <div data-testid="actuator-loading" data-actuator-loading={id}>
        <Breadcrumb id={id} />
        <Spinner label={`Loading ${id}…`} />
      </div>
    );
  const a = own;

  // The test whose signals are shown: the one picked in the list, else the latest accepted one.
  const latestAccepted = trend.data ? lastAccepted(trend.data) : null;
  const shownTest = selectedTest ?? latestAccepted;

  return (
    <div class="actuator" data-testid="actuator-page" data-actuator={a.actuator_id}>
      <Breadcrumb id={id} />
      <p class="print-only muted small">
        EMA fleet health · report of {a.actuator_id} · printed {formatDateTime(new Date().toISOString())} (UTC)
      </p>
      <Header a={a} clock={trend.data?.clock} onRerunSettings={onRerunSettings} onChanged={reloadAll} />
      {trend.data && latestAccepted && <WhyStatus uid={latestAccepted} trend={trend.data} status={a.status} />}
      <AlarmsPanel alarms={alarms.data?.data} error={alarms.error} onRetry={alarms.reload} onAcked={reloadAll} />

      <section class="card" aria-labelledby="trend-h">
        <div class="card-head">
          <div>
            <h2 id="trend-h">Parameter trends</h2>
            <p class="card-sub">
              {mode === "change"
                ? "Change of each physical parameter against the baseline it is compared with, per accepted test."
                : "Each estimate in SI units; the bands follow the baseline in force."}
            </p>
          </div>
          <ExportButtons
            label="Export the trend"
            files={[
              { path: `/api/v1/actuators/${encodeURIComponent(id)}/trend.csv`, name: `${id}-trend.csv`, text: "CSV" },
              { path: `/api/v1/actuators/${encodeURIComponent(id)}/trend.png`, name: `${id}-trend.png`, text: "PNG" },
              { path: `/api/v1/actuators/${encodeURIComponent(id)}/trend.svg`, name: `${id}-trend.svg`, text: "SVG" },
            ]}
          />
          <div class="segmented" role="radiogroup" aria-label="Trend values">
            <button
              type="button"
              role="radio"
              aria-checked={mode === "change"}
              data-testid="mode-change"
              onClick={() => setParam("mode", null)}
            >
              % vs baseline
            </button>
            <button
              type="button"
              role="radio"
              aria-checked={mode === "absolute"}
              data-testid="mode-absolute"
              onClick={() => setParam("mode", "absolute")}
            >
              Absolute (SI)
            </button>
          </div>
        </div>
        <TrendLegend />
        {trend.error && !trend.data && <ErrorPanel error={trend.error} onRetry={trend.reload} what="The trend" compact />}
        {!trend.data && !trend.error && <Spinner label="Loading the trend…" />}
        {trend.data && trend.data.t.length === 0 && (
          <EmptyState title="No tests yet" icon="∿">
            <p>
              The trend starts with the first perturbation test. Request one below, or wait for the gateway's schedule.
            </p>
          </EmptyState>
        )}
        {trend.data && <VersionNotice trend={trend.data} />}
        {trend.data && trend.data.t.length > 0 && (
          <TrendGrid
            trend={trend.data}
            mode={mode}
            blame={a.blame}
            level={a.status === "alarm" || a.status === "watch" ? a.status : undefined}
          />
        )}
      </section>

      <section class="card" aria-labelledby="fit-h">
        <div class="card-head">
          <div>
            <h2 id="fit-h">Measured and model output</h2>
            <p class="card-sub">
              The recorded current and speed of a test against the identified model's simulated output. Drag to
              zoom, double-click to see the whole test.
            </p>
          </div>
        </div>
        {shownTest ? (
          <Signals uid={shownTest} onLatest={selectedTest ? () => setParam("test", null) : undefined} />
        ) : trend.data ? (
          <p class="muted">No accepted test yet: there is no model to compare with.</p>
        ) : null}
      </section>

      <div class="two-col">
        <section class="card" aria-labelledby="tests-h">
          <div class="card-head">
            <h2 id="tests-h">Tests</h2>
            <span class="muted small">{tests.data ? `${formatCount(tests.data.count)} in all, newest first` : ""}</span>
          </div>
          <TestsTable
            tests={tests.data?.data}
            count={tests.data?.count ?? 0}
            error={tests.error}
            page={testsPage}
            selected={shownTest}
            onPage={(p) => setParam("tp", p > 1 ? String(p) : null)}
            onSelect={(uid) => setParam("test", uid)}
            onRetry={tests.reload}
          />
        </section>
        {trendSettled && <BaselinesCard id={id} />}
      </div>
    </div>
  );
}

function lastAccepted(t: Trend): string | null {
  for (let i = t.t.length - 1; i >= 0; i--) if (t.accepted[i]) return t.test_uid[i];
  return null;
}

function Breadcrumb({ id }: { id: string }) {
  return (
    <nav class="breadcrumb" aria-label="Breadcrumb">
      <a href="#/">Fleet</a>
      <span aria-hidden="true">/</span>
      <span aria-current="page">{id}</span>
    </nav>
  );
}

function Header({
  a,
  clock,
  onRerunSettings,
  onChanged,
}: {
  a: Actuator;
  clock: Clock | undefined;
  onRerunSettings: () => void;
  onChanged: () => void;
}) {
  const { api, keys, notify, rerunUrl, signIn } = useApp();
  const now = useNow(30_000);
  const [rebaselineOpen, setRebaselineOpen] = useState(false);
  const [requestError, setRequestError] = useState<ApiError | null>(null);
  const [requesting, setRequesting] = useState(false);
  const [request, setRequest] = useState<TestRequest | null>(null);
  useFollowRequest(request, setRequest, onChanged);
  const live = rerunLink(rerunUrl, a.actuator_id);
  const role = keys.role();
  const change = signedChange(a.latest?.parameters, a.baseline?.parameters, a.worst_parameter);
  const forecast = a.forecast as Forecast | null | undefined;
  const ft = forecastText(forecast, clock);
  const fit = a.latest?.fit_percent?.overall;

  const requestTest = async () => {
    setRequesting(true);
    setRequestError(null);
    try {
      const r = await api.requestTest(a.actuator_id);
      setRequest(r);
      notify(`Perturbation test requested for ${a.actuator_id}.`);
    } catch (e) {
      setRequestError(asApiError(e));
    } finally {
      setRequesting(false);
    }
  };
  const hint = role && !roleMay(role, "request_test") ? `a ${role} key may not do this` : undefined;
  // A test request needs a maintainer or admin key: without one the button says why, not a 401.
  const mayRequest = role !== null && roleMay(role, "request_test");
  const requestWhy = role === null ? "Requesting a test needs a maintainer key." : hint ? `Requesting a test: ${hint}.` : null;

  return (
    <section class="act-head" aria-labelledby="act-title">
      <div class="act-title-row">
        <div class="act-title">
          <h1 id="act-title">
            {a.actuator_id}
            {a.name && <span class="act-name">{a.name}</span>}
          </h1>
          <div class="act-status">
            <StatusBadge status={a.status} large />
            <span class="muted">{a.fault ? faultLabel(a.fault) : STATUS_HINT[a.status]}</span>
            {a.blame.length > 0 && (
              <span class="act-blame">
                to blame: <ParamList params={a.blame} />
              </span>
            )}
          </div>
        </div>
        <div class="act-actions">
          <button
            type="button"
            class="btn"
            onClick={requestTest}
            disabled={requesting || !mayRequest}
            aria-describedby={requestWhy ? "request-why" : undefined}
            data-testid="request-test"
          >
            {requesting ? "Requesting…" : "Request a test"}
          </button>
          <button type="button" class="btn" onClick={() => setRebaselineOpen(true)} title={hint} data-testid="rebaseline">
            Re-baseline…
          </button>
          <button type="button" class="btn btn-ghost" onClick={() => window.print()} data-testid="print">
            Print report
          </button>
          {live ? (
            <a class="btn btn-primary" href={live} target="_blank" rel="noreferrer" data-testid="live-view">
              Live view ↗
            </a>
          ) : (
            <button type="button" class="btn btn-ghost" onClick={onRerunSettings} data-testid="live-view-setup">
              Set up live view
            </button>
          )}
        </div>
      </div>
      {requestWhy && (
        <p class="act-why small muted" id="request-why" data-testid="request-why">
          {requestWhy}{" "}
          {role === null && (
            <button type="button" class="linklike" onClick={() => signIn()}>
              Sign in
            </button>
          )}
        </p>
      )}
      {requestError && <ErrorPanel error={requestError} compact what="Test not requested" />}
      {request && <RequestCallout r={request} />}
      <dl class="stats">
        <div>
          <dt>Worst change</dt>
          <dd>
            {a.worst_parameter ? (
              <>
                {formatPct(change ?? a.worst_change_pct)} <span class="muted">{a.worst_parameter}</span>
              </>
            ) : (
              "—"
            )}
          </dd>
        </div>
        <div data-testid="forecast" data-state={forecast?.state ?? "none"}>
          <dt>Time to alarm</dt>
          <dd title="projected from the recent trend, with its confidence interval">
            {ft.main}
            {ft.reason && <span class="stat-note">{ft.reason}</span>}
            {clock?.demo && (
              <span class="stat-note" data-testid="clock">
                {clock.label}
                {ft.service ? `: ${ft.service}` : ""}
              </span>
            )}
          </dd>
        </div>
        <div>
          <dt>Last test</dt>
          <dd>
            <Time iso={a.last_test_at} text={formatRelative(a.last_test_at, now)} />
          </dd>
        </div>
        <div>
          <dt>Tests</dt>
          <dd>{formatCount(a.tests_count)}</dd>
        </div>
        <div>
          <dt>Latest fit R<sub>T</sub><sup>2</sup></dt>
          <dd>{fit !== undefined ? `${fit.toFixed(1)} %` : "—"}</dd>
        </div>
        <div>
          <dt>Baseline</dt>
          <dd>
            {a.baseline ? (
              a.baseline.state === "forming" ? (
                `forming, ${a.baseline.tests.length} of ${a.baseline.tests_required} tests`
              ) : (
                <span title={`active since ${formatDateTime(a.baseline.activated_at ?? a.baseline.created_at)}: ${a.baseline.reason}`}>
                  active, {a.baseline.tests.length} tests
                </span>
              )
            ) : (
              "none yet"
            )}
          </dd>
        </div>
        <div>
          <dt>Open alarms</dt>
          <dd>{a.open_alarms}</dd>
        </div>
      </dl>
      {a.latest && a.baseline?.parameters && <ParamTable a={a} />}
      <RebaselineDialog
        actuatorId={a.actuator_id}
        open={rebaselineOpen}
        onClose={() => setRebaselineOpen(false)}
        onDone={() => {
          setRebaselineOpen(false);
          onChanged();
        }}
      />
    </section>
  );
}

/** Follow a test request until it is done or failed (every 3 s); `onDone` reloads the page's data
 * so that the new test's result appears. */
function useFollowRequest(r: TestRequest | null, set: (r: TestRequest) => void, onDone: () => void) {
  const { api } = useApp();
  const onDoneRef = useRef(onDone);
  onDoneRef.current = onDone;
  const open = r !== null && (r.state === "pending" || r.state === "running");
  useEffect(() => {
    if (!r || !open) return undefined;
    const c = new AbortController();
    const id = window.setInterval(() => {
      api.testRequests(r.actuator_id, c.signal).then(
        (list) => {
          const now = list.data.find((x) => x.request_id === r.request_id);
          if (!now || now.state === r.state) return;
          set(now);
          if (now.state === "done") onDoneRef.current();
        },
        () => undefined, // a missed poll is retried at the next tick
      );
    }, 3000);
    return () => {
      window.clearInterval(id);
      c.abort();
    };
  }, [api, r?.request_id, r?.state, open]);
}

function RequestCallout({ r }: { r: TestRequest }) {
  const text =
    r.state === "pending"
      ? `Test request #${r.request_id} is pending: the gateway runs it when the actuator is idle.`
      : r.state === "running"
        ? `Test request #${r.request_id} is running: claimed by ${r.claimed_by ?? "a gateway"}${r.claimed_at ? ` at ${formatDateTime(r.claimed_at)}` : ""}.`
        : r.state === "done"
          ? `Test request #${r.request_id} is done${r.completed_at ? ` (${formatDateTime(r.completed_at)})` : ""}: test ${r.test_uid ?? ""} is analysed and shown below.`
          : `Test request #${r.request_id} failed: ${r.detail || "the gateway gave no reason"}.`;
  return (
    <p class={`callout ${r.state === "failed" ? "callout-warn" : "callout-ok"}`} role="status" data-testid="request-callout" data-state={r.state}>
      {text}
    </p>
  );
}

/** "Why this status": each parameter's change against its thresholds and the detector's evidence,
 * in words, from the latest accepted test's assessment. */
function WhyStatus({ uid, trend, status }: { uid: string; trend: Trend; status: string }) {
  const { api } = useApp();
  const t = useResource(`why:${uid}`, (s) => api.getTest(uid, s));
  const per = (t.data?.health as { parameters?: Record<string, ParamHealth> } | null | undefined)?.parameters;
  if (!per || status === "unknown") return null;
  const th = trend.thresholds;
  // The parameters worth a word: not ok, or past half their watch threshold; else the largest.
  const shown = PARAMS.filter((p) => per[p] && (per[p].level !== "ok" || Math.abs(per[p].change_pct) >= th.watch_pct[p] / 2));
  const list = shown.length ? shown : [PARAMS.reduce((x, y) => (Math.abs(per[y]?.change_pct ?? 0) / th.watch_pct[y] > Math.abs(per[x]?.change_pct ?? 0) / th.watch_pct[x] ? y : x))];
  return (
    <details class="why-status" data-testid="why-status" open={status !== "ok"}>
      <summary>Why this status</summary>
      <p class="muted small">
        A level rises only when the tests show, with the confidence of the detector's design, that a change is past its
        threshold: a change past a threshold but within its uncertainty is not yet a watch.
      </p>
      <ul>
        {list.map((p) => (
          <li key={p} data-param={p}>
            {whyLevel(p, per[p], th.watch_pct[p], th.alarm_pct[p], th.cusum_h ?? 5)}
          </li>
        ))}
      </ul>
    </details>
  );
}

function ParamTable({ a }: { a: Actuator }) {
  const latest = a.latest!.parameters;
  const std = a.latest!.std;
  const base = a.baseline!.parameters!;
  return (
    <details class="param-details">
      <summary>Latest estimates against the baseline</summary>
      <div class="table-wrap">
        <table class="table table-compact">
          <thead>
            <tr>
              <th scope="col">Parameter</th>
              <th scope="col" class="num">Latest</th>
              <th scope="col" class="num">± std</th>
              <th scope="col" class="num">Baseline</th>
              <th scope="col" class="num">Change</th>
            </tr>
          </thead>
          <tbody>
            {PARAMS.map((p) => (
              <tr key={p}>
                <th scope="row">
                  {p} <span class="muted">{PARAM_INFO[p].name}</span>
                </th>
                <td class="num">{formatParam(p, latest[p])}</td>
                <td class="num">{formatParam(p, std[p], 2)}</td>
                <td class="num">{formatParam(p, base[p])}</td>
                <td class="num">{formatPct(signedChange(latest, base, p), 2)}</td>
              </tr>
            ))}
          </tbody>
        </table>
      </div>
    </details>
  );
}

function AlarmsPanel({
  alarms,
  error,
  onRetry,
  onAcked,
}: {
  alarms: Alarm[] | undefined;
  error: ApiError | undefined;
  onRetry: () => void;
  onAcked: () => void;
}) {
  const [acking, setAcking] = useState<Alarm | null>(null);
  if (error && !alarms) return <ErrorPanel error={error} onRetry={onRetry} what="Alarms" compact />;
  if (!alarms || alarms.length === 0) return null;
  const sorted = [...alarms].sort((x, y) => ALARM_STATE_RANK[x.state] - ALARM_STATE_RANK[y.state]);
  const open = sorted.filter((x) => x.state !== "cleared");
  const closed = sorted.length - open.length;
  return (
    <section class="card alarms-card" aria-labelledby="act-alarms-h" data-testid="actuator-alarms">
      <div class="card-head">
        <h2 id="act-alarms-h">Alarms</h2>
        <a class="small" href={href("/alarms", { actuator: alarms[0].actuator_id })}>
          History{closed ? ` (${closed} closed)` : ""} →
        </a>
      </div>
      {open.length === 0 && <p class="muted">No open alarm.</p>}
      <ul class="alarm-list">
        {open.map((al) => (
          <li key={al.alarm_id} class="alarm-item" data-alarm={al.alarm_id} data-state={al.state}>
            <SeverityBadge severity={al.severity} />
            <div class="alarm-body">
              <div class="alarm-line">
                <b>{al.cause}</b> <ParamList params={al.parameters} /> <AlarmStateTag state={al.state} />
              </div>
              <div class="alarm-message">{al.message}</div>
              <div class="muted small">
                Raised {formatDateTime(al.raised_at)}
                {al.acknowledged_by && (
                  <>
                    {" "}
                    · acknowledged by {al.acknowledged_by}: “{al.comment}”
                  </>
                )}
              </div>
            </div>
            {needsAck(al.state) && (
              <button type="button" class="btn btn-primary btn-sm" onClick={() => setAcking(al)} data-testid="ack">
                Acknowledge…
              </button>
            )}
          </li>
        ))}
      </ul>
      <AckDialog
        alarm={acking}
        onClose={() => setAcking(null)}
        onDone={() => {
          setAcking(null);
          onAcked();
        }}
      />
    </section>
  );
}

function TrendLegend() {
  return (
    <div class="legend" aria-label="Legend">
      <span class="legend-item">
        <span class="legend-point" /> estimate ± 1 std
      </span>
      <span class="legend-item">
        <span class="legend-band legend-watch" /> watch band
      </span>
      <span class="legend-item">
        <span class="legend-band legend-alarm" /> alarm band
      </span>
      <span class="legend-item">
        <span class="legend-vline" /> new baseline
      </span>
      <span class="legend-item">
        <span class="legend-x">×</span> refused test
      </span>
    </div>
  );
}

function TrendGrid({
  trend,
  mode,
  blame,
  level,
}: {
  trend: Trend;
  mode: TrendMode;
  blame: string[];
  level?: "watch" | "alarm";
}) {
  // Render timing: from the data in hand to all six plots drawn (data-render-ms on the grid).
  const drawn = useRef(new Set<string>());
  const started = useRef(0);
  const grid = useRef<HTMLDivElement>(null);
  const series = useMemo(() => {
    drawn.current = new Set();
    started.current = performance.now();
    return allSeries(trend, mode);
  }, [trend, mode]);
  const xRange = useMemo((): [number, number] => {
    const x = series[0].x;
    const lo = x[0];
    const hi = x[x.length - 1];
    const pad = Math.max((hi - lo) * 0.02, 3600);
    return [lo - pad, hi + pad];
  }, [series]);
  const onDrawn = useCallback((param: string) => {
    drawn.current.add(param);
    if (drawn.current.size === PARAMS.length) {
      performance.mark("ema:trend-drawn");
      grid.current?.setAttribute("data-drawn", mode);
      grid.current?.setAttribute("data-render-ms", (performance.now() - started.current).toFixed(1));
    }
  }, [mode]);
  const [showTable, setShowTable] = useState(false);
  return (
    <>
      <div
        class="trend-grid"
        ref={grid}
        data-testid="trend-grid"
        data-mode={mode}
        data-tests={trend.t.length}
        data-drawn="none"
      >
        {series.map((s) => (
          <TrendPlot
            key={`${s.param}:${mode}`}
            series={s}
            syncKey={`trend-${trend.actuator_id}`}
            xRange={xRange}
            onDrawn={onDrawn}
            flag={level && blame.includes(s.param) ? level : undefined}
            forecast={trend.forecasts?.[s.param] ?? undefined}
            clock={trend.clock}
          />
        ))}
      </div>
      <details class="trend-table" onToggle={(e: JSX.TargetedEvent<HTMLDetailsElement>) => setShowTable(e.currentTarget.open)}>
        <summary>Trend values as a table</summary>
        {showTable && <TrendTable trend={trend} mode={mode} />}
      </details>
    </>
  );
}

function TrendTable({ trend, mode }: { trend: Trend; mode: TrendMode }) {
  const rows = trend.t.map((_, i) => i).reverse();
  return (
    <div class="table-wrap table-scroll">
      <table class="table table-compact">
        <thead>
          <tr>
            <th scope="col">Test time</th>
            {PARAMS.map((p) => (
              <th scope="col" class="num sym" key={p}>
                {p}
              </th>
            ))}
          </tr>
        </thead>
        <tbody>
          {rows.map((i) => (
            <tr key={trend.test_uid[i]}>
              <td>{formatDateTime(trend.t[i])}</td>
              {PARAMS.map((p) => {
                const col = trend.parameters[p];
                if (!trend.accepted[i]) return <td key={p} class="num muted">refused</td>;
                return (
                  <td class="num" key={p}>
                    {mode === "change" ? formatPct(col.change_pct[i], 2) : formatParam(p, col.value[i])}
                  </td>
                );
              })}
            </tr>
          ))}
        </tbody>
      </table>
    </div>
  );
}

function Signals({ uid, onLatest }: { uid: string; onLatest?: () => void }) {
  const { api } = useApp();
  const raw = useResource(`raw:${uid}`, (s) => api.raw(uid, s));
  const test = useResource(`test:${uid}`, (s) => api.getTest(uid, s));
  const lines = useMemo(() => {
    const r = raw.data;
    if (!r) return null;
    const cur: SignalLine[] = [{ label: "measured", values: r.i, kind: "measured" }];
    const spd: SignalLine[] = [{ label: "measured", values: r.w, kind: "measured" }];
    if (r.model_i) cur.push({ label: "model", values: r.model_i, kind: "model" });
    if (r.model_w) spd.push({ label: "model", values: r.model_w, kind: "model" });
    return { cur, spd };
  }, [raw.data]);
  const analysis = test.data?.analysis;
  return (
    <div data-testid="signals" data-test={uid}>
      <div class="signals-meta">
        {test.data && (
          <>
            <span>
              Test of {formatDateTime(test.data.started_at)} ·{" "}
              {formatCount(test.data.n_samples)} samples at {test.data.sample_rate_hz ?? "?"} Hz
            </span>
            {analysis && !analysis.accepted && <span class="tag tag-refused">refused</span>}
            {analysis?.accepted && analysis.fit_percent.overall !== undefined && (
              <span>
                overall R<sub>T</sub>
                <sup>2</sup> {analysis.fit_percent.overall.toFixed(1)} %
              </span>
            )}
          </>
        )}
        {onLatest && (
          <button type="button" class="btn btn-ghost btn-sm" onClick={onLatest}>
            Show the latest accepted test
          </button>
        )}
      </div>
      {analysis && !analysis.accepted && (
        <p class="callout callout-warn">Refused: {analysis.reasons.join("; ")}. There is no model output for it.</p>
      )}
      {raw.error && raw.error.status === 410 && (
        <p class="callout callout-info" data-testid="raw-gone">
          {raw.error.detail}. Pick a newer test in the list below to see its signals.
        </p>
      )}
      {raw.error && raw.error.status !== 410 && <ErrorPanel error={raw.error} compact what="Signals" onRetry={raw.reload} />}
      {!raw.data && !raw.error && <Spinner label="Loading signals…" />}
      {raw.data && lines && (
        <div class="signals-grid">
          <SignalPlot title="Current" unit="A" t={raw.data.t} lines={lines.cur} fit={analysis?.accepted ? analysis.fit_percent.current : undefined} syncKey={`sig-${uid}`} />
          <SignalPlot title="Speed" unit="rad/s" t={raw.data.t} lines={lines.spd} fit={analysis?.accepted ? analysis.fit_percent.speed : undefined} syncKey={`sig-${uid}`} />
        </div>
      )}
    </div>
  );
}

function TestsTable({
  tests,
  count,
  error,
  page,
  selected,
  onPage,
  onSelect,
  onRetry,
}: {
  tests: TestRun[] | undefined;
  count: number;
  error: ApiError | undefined;
  page: number;
  selected: string | null;
  onPage: (p: number) => void;
  onSelect: (uid: string) => void;
  onRetry: () => void;
}) {
  if (error && !tests) return <ErrorPanel error={error} onRetry={onRetry} compact what="Tests" />;
  if (!tests) return <Spinner label="Loading tests…" />;
  if (count === 0) return <p class="muted">No tests yet.</p>;
  const pages = Math.max(1, Math.ceil(count / TESTS_PAGE));
  return (
    <>
      <div class="table-wrap">
        <table class="table table-compact tests-table table-cards" data-testid="tests-table">
          <thead>
            <tr>
              <th scope="col">Started</th>
              <th scope="col">Result</th>
              <th scope="col" class="num">
                R<sub>T</sub>
                <sup>2</sup>
              </th>
              <th scope="col">Status</th>
              <th scope="col">
                <span class="visually-hidden">Signals</span>
              </th>
            </tr>
          </thead>
          <tbody>
            {tests.map((t) => (
              <tr key={t.test_uid} data-testid="test-row" data-accepted={String(t.analysis.accepted)} aria-selected={selected === t.test_uid}>
                <td data-label="Started">{formatDateTime(t.started_at)}</td>
                <td data-label="Result">
                  {t.analysis.accepted ? (
                    <span class="tag tag-accepted">accepted</span>
                  ) : (
                    <>
                      <span class="tag tag-refused">refused</span>
                      <div class="refusal" data-testid="refusal">
                        {t.analysis.reasons.join("; ")}
                      </div>
                    </>
                  )}
                </td>
                <td class="num" data-label="Fit">{t.analysis.fit_percent.overall !== undefined ? `${t.analysis.fit_percent.overall.toFixed(1)} %` : "—"}</td>
                <td data-label="Status">{t.status ? <StatusBadge status={t.status} /> : <span class="muted">—</span>}</td>
                <td class="num cell-actions">
                  {t.raw_available ? (
                    <button
                      type="button"
                      class="btn btn-ghost btn-sm"
                      aria-pressed={selected === t.test_uid}
                      onClick={() => {
                        onSelect(t.test_uid);
                        document.getElementById("fit-h")?.scrollIntoView({ behavior: "smooth", block: "start" });
                      }}
                    >
                      Signals
                    </button>
                  ) : (
                    <span class="muted small" title="the raw signals were dropped by the retention policy">
                      expired
                    </span>
                  )}
                </td>
              </tr>
            ))}
          </tbody>
        </table>
      </div>
      {pages > 1 && (
        <div class="pager pager-small">
          <button type="button" class="btn btn-sm" disabled={page <= 1} onClick={() => onPage(page - 1)}>
            ‹ Newer
          </button>
          <span class="muted small">
            Page {page} of {pages}
          </span>
          <button type="button" class="btn btn-sm" disabled={page >= pages} onClick={() => onPage(page + 1)}>
            Older ›
          </button>
        </div>
      )}
    </>
  );
}

function BaselinesCard({ id }: { id: string }) {
  const { api } = useApp();
  const b = useResource(`baselines:${id}`, (s) => api.listBaselines(id, s), { refreshMs: 60_000 });
  return (
    <section class="card" aria-labelledby="bl-h">
      <div class="card-head">
        <h2 id="bl-h">Baselines</h2>
      </div>
      {b.error && <ErrorPanel error={b.error} compact onRetry={b.reload} />}
      {b.data && b.data.count === 0 && <p class="muted">None yet: the first accepted tests form it.</p>}
      {b.data && (
        <ol class="baselines">
          {b.data.data.map((x) => (
            <li key={x.baseline_id} class={`baseline baseline-${x.state}`}>
              <div class="baseline-line">
                <span class={`tag tag-${x.state}`}>{x.state}</span>
                <span>{x.reason}</span>
              </div>
              <div class="muted small">
                {x.state === "forming"
                  ? `${x.tests.length} of ${x.tests_required} tests so far`
                  : `${x.tests.length} tests`}{" "}
                · by {x.created_by} · {formatDateTime(x.created_at)}
              </div>
            </li>
          ))}
        </ol>
      )}
    </section>
  );
}
