/** One actuator: health, trend small multiples (Figs. 10/11), the latest fit (Fig. 9), tests, alarms.
 *
 * The page is keyed by actuator id (app.tsx) and built from one component per card, each in its own
 * module of this folder. */

import "../../styles/actuator.css";
import { useCallback, useState } from "preact/hooks";
import { useApp } from "../../context";
import { formatCount, formatDateTime } from "../../lib/format";
import { useResource } from "../../lib/hooks";
import { href, replaceHash } from "../../lib/router";
import { formatRange, parseRange } from "../../lib/timeRange";
import type { Trend, TrendMode } from "../../lib/trend";
import { ErrorPanel, Spinner } from "../../components/ui";
import { AlarmsPanel } from "./AlarmsPanel";
import { BaselinesCard } from "./BaselinesCard";
import { Header } from "./Header";
import { LoopCard } from "./LoopCard";
import { Signals } from "./Signals";
import { TrendCard } from "./TrendCard";
import { TestsTable, TESTS_PAGE } from "./TestsTable";
import { WhyStatus } from "./WhyStatus";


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
  const range = parseRange(params.get("range"));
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
  // The rest of the page (the status in words, the signals, tests, baselines, loop card) waits
  // until the six plots are drawn: their requests and renders would otherwise share the main
  // thread and the server with the plots, which are what the page is opened for. Without plots
  // (no test yet, a failed trend) it waits for the trend's answer only.
  const [plotsDrawn, setPlotsDrawn] = useState(false);
  // Once the browser is idle after drawing them (the plots are painted), at most 300 ms later.
  const onPlotsDrawn = useCallback(() => whenIdle(() => setPlotsDrawn(true), 300), []);
  const trendSettled =
    trend.error !== undefined || (trend.data !== undefined && (trend.data.t.length === 0 || plotsDrawn));
  const tests = useResource(
    `tests:${id}:${testsPage}`,
    (s) => api.listTests(id, { limit: TESTS_PAGE, offset: (testsPage - 1) * TESTS_PAGE }, s),
    { enabled: trendSettled },
  );
  // The test whose signals are shown: the one picked in the list, else the latest accepted one.
  const latestAccepted = trend.data ? lastAccepted(trend.data) : null;
  const shownTest = selectedTest ?? latestAccepted;
  // The latest accepted test, read once for the status in words and (unless another test is
  // picked) the signals' heading.
  const latestTest = useResource(
    `test:${latestAccepted}`,
    (s) => api.getTest(latestAccepted as string, s),
    { enabled: trendSettled && latestAccepted !== null },
  );
  // Its data only while it is that test's (a stale answer for the previous one is not shown).
  const latestData = latestTest.dataKey === `test:${latestAccepted}` ? latestTest.data : undefined;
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


  return (
    <div class="actuator" data-testid="actuator-page" data-actuator={a.actuator_id}>
      <Breadcrumb id={id} />
      <p class="print-only muted small">
        EMA fleet health · report of {a.actuator_id} · printed {formatDateTime(new Date().toISOString())} (UTC)
      </p>
      <Header a={a} clock={trend.data?.clock} onRerunSettings={onRerunSettings} onChanged={reloadAll} />
      {trendSettled && trend.data && latestAccepted && (
        <WhyStatus test={latestData} trend={trend.data} status={a.status} />
      )}
      <AlarmsPanel alarms={alarms.data?.data} error={alarms.error} onRetry={alarms.reload} onAcked={reloadAll} />

      <TrendCard
        id={id}
        trend={trend}
        mode={mode}
        onMode={(m) => setParam("mode", m === "change" ? null : m)}
        range={range}
        onRange={(c) => setParam("range", formatRange(c))}
        blame={a.blame}
        level={a.status === "alarm" || a.status === "watch" ? a.status : undefined}
        onDrawn={onPlotsDrawn}
      />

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
        {!trendSettled ? null : shownTest ? (
          <Signals
            uid={shownTest}
            latest={shownTest === latestAccepted ? { data: latestData } : undefined}
            onLatest={selectedTest ? () => setParam("test", null) : undefined}
          />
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
      {trendSettled && <LoopCard id={id} />}
    </div>
  );
}

/** Run `fn` when the browser is idle (requestIdleCallback, which not every browser has: else
 * after the next frame), or after `timeoutMs` at the latest. */
function whenIdle(fn: () => void, timeoutMs: number) {
  if (typeof window.requestIdleCallback === "function") window.requestIdleCallback(fn, { timeout: timeoutMs });
  else requestAnimationFrame(() => window.setTimeout(fn, 0));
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
