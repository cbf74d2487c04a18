/** The trend small multiples (the paper's Figs. 10/11): six plots on one time axis, and the table. */

import type { JSX } from "preact";
import { useCallback, useMemo, useRef, useState } from "preact/hooks";
import { TrendPlot } from "../../components/trendPlot";
import { formatDateTime, formatParam, formatPct } from "../../lib/format";
import { PARAMS } from "../../lib/params";
import { formatRange, windowOf, type RangeChoice } from "../../lib/timeRange";
import { allSeries, type Trend, type TrendMode } from "../../lib/trend";

/** The plots' key; the temperature's line and the faint as-measured points only when drawn. */
export function TrendLegend({ temperature = false }: { temperature?: boolean }) {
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
      {temperature && (
        <>
          <span class="legend-item">
            <span class="legend-point legend-point-faint" /> as measured (before referral to 20 °C)
          </span>
          <span class="legend-item" data-testid="legend-temperature">
            <span class="legend-line legend-temperature" /> winding temperature (right axis, °C)
          </span>
        </>
      )}
    </div>
  );
}

export function TrendGrid({
  trend,
  mode,
  blame,
  level,
  range,
  onRange,
  onDrawn: onAllDrawn,
}: {
  /** Called when the six plots have been drawn (each time the series change). */
  onDrawn?: () => void;
  trend: Trend;
  mode: TrendMode;
  blame: string[];
  level?: "watch" | "alarm";
  /** The time window: a preset or a dragged window. */
  range: RangeChoice;
  onRange: (c: RangeChoice) => void;
}) {
  // Render timing: from the data in hand to all six plots drawn (data-render-ms on the grid).
  const drawn = useRef(new Set<string>());
  const onAllDrawnRef = useRef(onAllDrawn);
  onAllDrawnRef.current = onAllDrawn;
  const started = useRef(0);
  const grid = useRef<HTMLDivElement>(null);
  const widthHint = useRef<number | null>(null);
  const series = useMemo(() => {
    drawn.current = new Set();
    widthHint.current = null;
    started.current = performance.now();
    return allSeries(trend, mode);
  }, [trend, mode]);
  const rangeKey = formatRange(range);
  const xRange = useMemo(() => windowOf(range, series[0].x), [series, rangeKey]);
  const onZoom = useCallback(
    (w: [number, number] | null) => onRange(w === null ? { preset: "all" } : { from: w[0], to: w[1] }),
    [onRange],
  );
  const onDrawn = useCallback((param: string) => {
    drawn.current.add(param);
    if (drawn.current.size === PARAMS.length) {
      performance.mark("ema:trend-drawn");
      grid.current?.setAttribute("data-drawn", mode);
      grid.current?.setAttribute("data-render-ms", (performance.now() - started.current).toFixed(1));
      onAllDrawnRef.current?.();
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
        data-range={rangeKey ?? "all"}
        data-x-min={Math.round(xRange[0])}
        data-x-max={Math.round(xRange[1])}
      >
        {series.map((s) => (
          <TrendPlot
            key={`${s.param}:${mode}`}
            series={s}
            syncKey={`trend-${trend.actuator_id}`}
            xRange={xRange}
            onZoom={onZoom}
            onDrawn={onDrawn}
            flag={level && blame.includes(s.param) ? level : undefined}
            widthHint={widthHint}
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
    // A scrolling box is a stop of the keyboard (so that it scrolls without a mouse), named for readers.
    <div class="table-wrap table-scroll" tabIndex={0} role="region" aria-label="Trend values, newest first">
      <table class="table table-compact table-cards trend-values">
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
              <th scope="row">{formatDateTime(trend.t[i])}</th>
              {PARAMS.map((p) => {
                const col = trend.parameters[p];
                if (!trend.accepted[i]) return <td key={p} class="num muted" data-label={p}>refused</td>;
                return (
                  <td class="num" key={p} data-label={p}>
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
