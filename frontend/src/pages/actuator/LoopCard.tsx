/** The closed-loop identification of one actuator: mass, friction and offset at the load, with the
 * health level of each monitored parameter against its baseline (GET /actuators/{id}/loop-trend). */

import { type LoopTrend } from "../../api/client";
import { EmptyState, ErrorPanel, ExportButtons, Spinner } from "../../components/ui";
import { useApp } from "../../context";
import { formatDateTime, formatPct } from "../../lib/format";
import { useResource } from "../../lib/hooks";

const LABELS: Record<string, string> = {
  mass_kg: "Mass M",
  viscous_Ns_per_m: "Viscous friction Fv",
  coulomb_N: "Coulomb friction Fc",
  offset_N: "Offset",
};

function formatSi(v: number | undefined, unit: string): string {
  if (v === undefined || !Number.isFinite(v)) return "—";
  const digits = Math.max(0, 3 - Math.floor(Math.log10(Math.abs(v) || 1)));
  return `${v.toFixed(Math.min(digits, 6)).replace("-", "−")}\u2009${unit}`;
}

export function LoopCard({ id }: { id: string }) {
  const { api, refreshMs } = useApp();
  const slow = refreshMs ? Math.max(refreshMs, 30_000) : undefined;
  const t = useResource(`loop:${id}`, (s) => api.loopTrend(id, s), { refreshMs: slow });
  return (
    <section class="card" aria-labelledby="loop-h" data-testid="loop-card">
      <div class="card-head">
        <div>
          <h2 id="loop-h">Closed-loop identification</h2>
          <p class="card-sub">
            Mass and friction at the load from the tests run with the position loop kept closed (steps plus noise on
            the current demand). Friction and mass are judged against their baseline; the offset is shown, not judged.
          </p>
        </div>
        <ExportButtons
          label="Export the closed-loop trend"
          files={[
            { path: `/api/v1/actuators/${encodeURIComponent(id)}/loop-trend.csv`, name: `${id}-loop-trend.csv`, text: "CSV" },
            { path: `/api/v1/actuators/${encodeURIComponent(id)}/loop-trend.png`, name: `${id}-loop-trend.png`, text: "PNG" },
          ]}
        />
      </div>
      {t.error && !t.data && <ErrorPanel error={t.error} onRetry={t.reload} what="The closed-loop trend" compact />}
      {!t.data && !t.error && <Spinner label="Loading the closed-loop trend…" />}
      {t.data && t.data.count === 0 && (
        <EmptyState title="No closed-loop test yet" icon="∿">
          <p>The gateway runs them on actuators under live control (ema gateway --closed-loop all --loop-test-every S).</p>
        </EmptyState>
      )}
      {t.data && t.data.count > 0 && <LoopTable trend={t.data} />}
    </section>
  );
}

function LoopTable({ trend }: { trend: LoopTrend }) {
  const last = trend.points[trend.points.length - 1];
  const baseline = trend.baseline;
  return (
    <>
      <p class="small" data-testid="loop-level" data-level={trend.level}>
        Level: <span class={`tag tag-${trend.level}`}>{trend.level}</span>{" "}
        <span class="muted">
          · {trend.count} accepted test{trend.count === 1 ? "" : "s"} · newest {formatDateTime(last.started_at)}
          {baseline ? ` · baseline of ${baseline.n}` : ` · baseline forms after ${trend.thresholds.n_baseline}`}
        </span>
      </p>
      <table class="table" data-testid="loop-table">
        <thead>
          <tr>
            <th scope="col">Parameter</th>
            <th scope="col">Newest</th>
            <th scope="col">± std</th>
            <th scope="col">Baseline</th>
            <th scope="col">Change</th>
            <th scope="col">Level</th>
          </tr>
        </thead>
        <tbody>
          {trend.parameters.map((p) => {
            const unit = trend.units[p] ?? "";
            const level = last.levels[p];
            return (
              <tr key={p} data-param={p}>
                <th scope="row">{LABELS[p] ?? p}</th>
                <td>{formatSi(last.parameters[p], unit)}</td>
                <td>{formatSi(last.std[p], unit)}</td>
                <td>{baseline ? formatSi(baseline.parameters[p], unit) : "—"}</td>
                <td>{last.in_baseline ? "—" : formatPct(last.change_pct[p])}</td>
                <td>{level ? <span class={`tag tag-${level}`}>{level}</span> : <span class="muted">not judged</span>}</td>
              </tr>
            );
          })}
        </tbody>
      </table>
    </>
  );
}
