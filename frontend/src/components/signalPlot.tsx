/** A test's recorded signal against the model's simulated output, in uPlot (drag to zoom). */

import "../styles/trends.css";
import { useEffect, useRef } from "preact/hooks";
import uPlot from "uplot";
import { formatNumber } from "../lib/format";
import { COLORS, FONT } from "./plotStyle";

export interface SignalLine {
  label: string;
  values: (number | null)[];
  kind: "measured" | "model";
}

export function SignalPlot({
  title,
  unit,
  t,
  lines,
  fit,
  height = 200,
  syncKey,
}: {
  title: string;
  unit: string;
  /** Sample times [s] (null: none, the API's columns are nullable). */
  t: (number | null)[];
  lines: SignalLine[];
  fit?: number;
  height?: number;
  syncKey: string;
}) {
  const box = useRef<HTMLDivElement>(null);
  useEffect(() => {
    const el = box.current;
    if (!el) return undefined;
    const opts: uPlot.Options = {
      width: Math.max(240, el.clientWidth),
      height,
      legend: { show: false },
      padding: [10, 12, 0, 0],
      cursor: { sync: { key: syncKey }, drag: { x: true, y: false } },
      scales: { x: { time: false } },
      axes: [
        {
          stroke: COLORS.axis,
          font: FONT,
          size: 30,
          grid: { stroke: COLORS.grid, width: 1 },
          ticks: { stroke: COLORS.grid, width: 1, size: 4 },
          values: (_u, splits) => splits.map((v) => `${formatNumber(v, 3)} s`),
        },
        {
          stroke: COLORS.axis,
          font: FONT,
          size: 50,
          grid: { stroke: COLORS.grid, width: 1 },
          ticks: { show: false },
          values: (_u, splits) => splits.map((v) => formatNumber(v, 3)),
        },
      ],
      series: [
        {},
        ...lines.map((l) => ({
          label: l.label,
          stroke: l.kind === "model" ? COLORS.model : COLORS.measured,
          width: l.kind === "model" ? 1.25 : 1.5,
          points: { show: false },
        })),
      ],
    };
    const u = new uPlot(opts, [t, ...lines.map((l) => l.values)] as uPlot.AlignedData, el);
    // Open on the first second, where the model's fit can be seen; double-click shows it all.
    const end = t[t.length - 1] ?? 0;
    if (end > 1.5) u.setScale("x", { min: t[0] ?? 0, max: (t[0] ?? 0) + 1 });
    const ro = new ResizeObserver(() => {
      const w = Math.max(240, el.clientWidth);
      if (Math.abs(w - u.width) > 1) u.setSize({ width: w, height });
    });
    ro.observe(el);
    return () => {
      ro.disconnect();
      u.destroy();
    };
  }, [t, lines, height, syncKey]);
  return (
    <figure class="signal-plot" data-testid={`signal-${title.toLowerCase()}`}>
      <figcaption class="signal-head">
        <span class="signal-title">
          {title} <span class="muted">[{unit}]</span>
        </span>
        <span class="signal-legend" aria-hidden="true">
          {lines.map((l) => (
            <span key={l.label} class={`legend-item legend-${l.kind}`}>
              <span class="legend-swatch" />
              {l.label}
            </span>
          ))}
        </span>
        {fit !== undefined && (
          <span class="signal-fit" title="coefficient of determination of the model's simulated output">
            R<sub>T</sub>
            <sup>2</sup> = {fit.toFixed(1)} %
          </span>
        )}
      </figcaption>
      <div
        ref={box}
        class="signal-canvas"
        role="img"
        aria-label={`${title}: measured and model over ${t.length} samples${fit !== undefined ? `, R_T² ${fit.toFixed(1)} %` : ""}`}
      />
    </figure>
  );
}
