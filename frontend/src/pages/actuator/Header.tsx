/** The actuator page's head: name, status, actions (test request, re-baseline, print, live view),
 * the headline figures and the latest estimates against the baseline. */

import { useEffect, useRef, useState } from "preact/hooks";
import { asApiError, type Actuator, type ApiError, type TestRequest } from "../../api/client";
import { RebaselineDialog } from "../../components/dialogs";
import { ErrorPanel, ParamList, StatusBadge, Time } from "../../components/ui";
import { useApp } from "../../context";
import { offerAction, roleMay } from "../../lib/auth";
import { isParam } from "../../lib/params";
import { formatCount, formatDateTime, formatPct, formatRelative, forecastText, signedChange, type Clock } from "../../lib/format";
import { useNow, useResource } from "../../lib/hooks";
import { rerunLink } from "../../lib/settings";
import { faultLabel, STATUS_HINT } from "../../lib/status";
import { ThermalStats } from "../../components/thermal";
import { ParamTable } from "./ParamTable";

export function Header({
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
  // The live view only while a gateway runs this actuator's loop (it reports which it runs).
  const loops = useResource(`live:${a.actuator_id}`, (sig) => api.liveLoops(a.actuator_id, sig), { refreshMs: 30_000 });
  // Unknown (undefined) until the list is read, and when it could not be: a failed request is not
  // "no gateway runs it".
  const looped = loops.data ? loops.data.count > 0 : undefined;
  const loopBy = loops.data?.data[0] ? `closed loop on ${loops.data.data[0].gateway}` : undefined;
  const live = looped ? rerunLink(rerunUrl, a.actuator_id) : null;
  const role = keys.role();
  // The API's signed change against the baseline in use (the model's while the own one forms).
  const given = a.worst_parameter && isParam(a.worst_parameter) ? (a.change_pct?.[a.worst_parameter] ?? null) : null;
  const change = given ?? signedChange(a.latest?.parameters, a.baseline?.parameters, a.worst_parameter);
  const forecast = a.forecast;
  const ft = forecastText(forecast, clock);
  const fit = a.latest?.fit_percent?.overall;

  const requestTest = async (kind: "test" | "loop" = "test") => {
    setRequesting(true);
    setRequestError(null);
    try {
      const r = await api.requestTest(a.actuator_id, kind);
      setRequest(r);
      notify(`${kind === "loop" ? "Closed-loop identification" : "Perturbation"} test requested for ${a.actuator_id}.`);
    } catch (e) {
      setRequestError(asApiError(e));
    } finally {
      setRequesting(false);
    }
  };
  // What a role may do, from the server's own table (fetched once per page).
  const roles = useResource("roles", (sig) => api.roles(sig));
  const hint = role && roles.data && !roleMay(roles.data, role, "request_test") ? `a ${role} key may not do this` : undefined;
  // A test request needs a maintainer or admin key: without one the button says why, not a 401.
  const mayRequest = offerAction(roles.data, roles.error !== undefined, role, "request_test");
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
            onClick={() => requestTest("test")}
            disabled={requesting || !mayRequest}
            aria-describedby={requestWhy ? "request-why" : undefined}
            data-testid="request-test"
          >
            {requesting ? "Requesting…" : "Request a test"}
          </button>
          {looped && (
            // Only where a gateway runs the loop: the closed-loop test runs on it, keeping control.
            <button
              type="button"
              class="btn"
              onClick={() => requestTest("loop")}
              disabled={requesting || !mayRequest}
              aria-describedby={requestWhy ? "request-why" : undefined}
              title={loopBy}
              data-testid="request-loop-test"
            >
              Request a closed-loop test
            </button>
          )}
          <button type="button" class="btn" onClick={() => setRebaselineOpen(true)} title={hint} data-testid="rebaseline">
            Re-baseline…
          </button>
          <button type="button" class="btn btn-ghost" onClick={() => window.print()} data-testid="print">
            Print report
          </button>
          {looped === false ? null : live ? (
            <a class="btn btn-primary" href={live} target="_blank" rel="noreferrer" data-testid="live-view" title={loopBy}>
              Live view ↗
            </a>
          ) : looped ? (
            <button type="button" class="btn btn-ghost" onClick={onRerunSettings} data-testid="live-view-setup">
              Set up live view
            </button>
          ) : null}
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
      {looped === false && (
        <p class="act-why small muted" data-testid="no-live-loop">
          No live view: no gateway runs {a.actuator_id} in closed loop now (<code>ema gateway --closed-loop</code>).
        </p>
      )}
      {loops.error && !loops.data && (
        <p class="act-why small muted" data-testid="live-loop-unknown">
          Live view unknown: which gateways run {a.actuator_id} in closed loop could not be read ({loops.error.detail}).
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
                {a.baseline_source === "model" && (
                  <span class="change-source" data-testid="against-model" title="its own baseline is still forming">
                    vs {a.model ?? "model"} fleet baseline
                  </span>
                )}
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
        <ThermalStats a={a} />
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
  const loop = r.kind === "loop";
  const text =
    r.state === "pending"
      ? loop
        ? `Closed-loop test request #${r.request_id} is pending: the gateway runs it on the live loop, which keeps control.`
        : `Test request #${r.request_id} is pending: the gateway runs it when the actuator is idle.`
      : r.state === "running"
        ? `Test request #${r.request_id} is running: claimed by ${r.claimed_by ?? "a gateway"}${r.claimed_at ? ` at ${formatDateTime(r.claimed_at)}` : ""}.`
        : r.state === "done"
          ? `Test request #${r.request_id} is done${r.completed_at ? ` (${formatDateTime(r.completed_at)})` : ""}: ${loop ? "closed-loop test" : "test"} ${r.test_uid ?? ""} is analysed and shown below.`
          : `Test request #${r.request_id} failed: ${r.detail || "the gateway gave no reason"}.`;
  return (
    <p class={`callout ${r.state === "failed" ? "callout-warn" : "callout-ok"}`} role="status" data-testid="request-callout" data-state={r.state}>
      {text}
    </p>
  );
}
