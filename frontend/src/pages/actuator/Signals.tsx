/** The recorded current and speed of one test against the identified model's simulated output. */

import { useMemo } from "preact/hooks";
import type { TestRun } from "../../api/client";
import { SignalPlot, type SignalLine } from "../../components/signalPlot";
import { ErrorPanel, Spinner } from "../../components/ui";
import { useApp } from "../../context";
import { formatCount, formatDateTime } from "../../lib/format";
import { useResource } from "../../lib/hooks";

export function Signals({
  uid,
  latest,
  onLatest,
}: {
  uid: string;
  /** The test as the page already reads it (the latest accepted one): not fetched again here. */
  latest?: { data: TestRun | undefined };
  onLatest?: () => void;
}) {
  const { api } = useApp();
  const raw = useResource(`raw:${uid}`, (s) => api.raw(uid, s));
  const own = useResource(`test:${uid}`, (s) => api.getTest(uid, s), { enabled: latest === undefined });
  const test = latest ?? own;
  const lines = useMemo(() => {
    const r = raw.data;
    if (!r) return null;
    const cur: SignalLine[] = r.i ? [{ label: "measured", values: r.i, kind: "measured" }] : [];
    const spd: SignalLine[] = r.w ? [{ label: "measured", values: r.w, kind: "measured" }] : [];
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
