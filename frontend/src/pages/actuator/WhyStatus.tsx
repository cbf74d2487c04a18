/** "Why this status", in words beside the numbers. */

import type { TestRun } from "../../api/client";
import { PARAMS } from "../../lib/params";
import { whyLevel, whyParams } from "../../lib/status";
import type { Trend } from "../../lib/trend";

/** "Why this status": each parameter's change against its thresholds and the detector's evidence,
 * in words, from the latest accepted test's assessment (`test`, read by the page). */
export function WhyStatus({ test, trend, status }: { test: TestRun | undefined; trend: Trend; status: string }) {
  const per = test?.health?.parameters;
  if (!per || status === "unknown") return null;
  const th = trend.thresholds;
  // The parameters worth a word: not ok, or past half their watch threshold; else the largest.
  const list = whyParams(per, PARAMS, th.watch_pct);
  if (!list.length) return null;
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
