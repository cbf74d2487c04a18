/** The actuator's baselines, newest first, with who made each and why. */

import { ErrorPanel } from "../../components/ui";
import { useApp } from "../../context";
import { formatDateTime } from "../../lib/format";
import { useResource } from "../../lib/hooks";

export function BaselinesCard({ id }: { id: string }) {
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
