/** The "Parameter trends" card: values as % change or in SI units, exports, the small multiples. */

import type { ApiError } from "../../api/client";
import { EmptyState, ErrorPanel, ExportButtons, Spinner } from "../../components/ui";
import { VersionNotice } from "../../components/versions";
import { formatDateTime } from "../../lib/format";
import { PRESETS, type RangeChoice } from "../../lib/timeRange";
import type { Trend, TrendMode } from "../../lib/trend";
import { TrendGrid, TrendLegend } from "./TrendGrid";

export function TrendCard({
  id,
  trend,
  mode,
  onMode,
  blame,
  level,
  range,
  onRange,
  onDrawn,
}: {
  /** Called once the six plots are drawn. */
  onDrawn?: () => void;
  id: string;
  trend: { data?: Trend; error?: ApiError; reload: () => void };
  mode: TrendMode;
  onMode: (m: TrendMode) => void;
  blame: string[];
  level?: "watch" | "alarm";
  range: RangeChoice;
  onRange: (c: RangeChoice) => void;
}) {
  return (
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
            onClick={() => onMode("change")}
          >
            % vs baseline
          </button>
          <button
            type="button"
            role="radio"
            aria-checked={mode === "absolute"}
            data-testid="mode-absolute"
            onClick={() => onMode("absolute")}
          >
            Absolute (SI)
          </button>
        </div>
      </div>
      {trend.data && trend.data.t.length > 0 && <RangeBar range={range} onRange={onRange} />}
      <TrendLegend temperature={trend.data?.temperature_c?.some((t) => t !== null) ?? false} />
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
          blame={blame}
          level={level}
          range={range}
          onRange={onRange}
          onDrawn={onDrawn}
        />
      )}
    </section>
  );
}

/** The time window's presets, and the dragged window when there is one (with the way back). */
function RangeBar({ range, onRange }: { range: RangeChoice; onRange: (c: RangeChoice) => void }) {
  const preset = "preset" in range ? range.preset : null;
  const iso = (t: number) => formatDateTime(new Date(t * 1000).toISOString());
  return (
    <div class="range-bar">
      <div class="segmented" role="radiogroup" aria-label="Time range of the trend plots">
        {PRESETS.map((p) => (
          <button
            type="button"
            role="radio"
            key={p.key}
            aria-checked={preset === p.key}
            data-testid={`range-${p.key}`}
            onClick={() => onRange({ preset: p.key })}
          >
            {p.label}
          </button>
        ))}
      </div>
      <span class="muted small" data-testid="range-note" aria-live="polite">
        {"from" in range ? (
          <>
            Zoomed to {iso(range.from)} – {iso(range.to)}.{" "}
            <button type="button" class="linklike" data-testid="range-reset" onClick={() => onRange({ preset: "all" })}>
              Show every test
            </button>
          </>
        ) : (
          "Drag across a plot to zoom in; double-click to see every test."
        )}
      </span>
    </div>
  );
}
