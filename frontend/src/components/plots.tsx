/** uPlot wrappers: a trend small multiple (bands, whiskers, baseline changes) and a signal plot. */

import { useEffect, useRef } from "preact/hooks";
import uPlot from "uplot";
import { forecastText, formatDateTime, formatNumber, formatPct, type Clock, type Forecast } from "../lib/format";
import { PARAM_INFO } from "../lib/params";
import { nearestPoint, type ParamSeries } from "../lib/trend";

const COLORS = {
  point: "#2b59c3",
  line: "rgba(43, 89, 195, 0.35)",
  whisker: "rgba(43, 89, 195, 0.45)",
  watch: "rgba(214, 158, 46, 0.13)",
  watchLine: "rgba(183, 121, 31, 0.65)",
  alarm: "rgba(200, 55, 45, 0.085)",
  alarmLine: "rgba(192, 53, 43, 0.7)",
  center: "rgba(30, 41, 59, 0.35)",
  baseline: "#6d28d9",
  refused: "rgba(100, 116, 139, 0.9)",
  grid: "rgba(15, 23, 42, 0.07)",
  axis: "#64748b",
  measured: "rgba(71, 85, 105, 0.55)",
  model: "#d9480f",
};

const FONT = '11px "Inter Variable", Inter, system-ui, sans-serif';

function utc(ts: number): Date {
  return uPlot.tzDate(new Date(ts * 1e3), "Etc/UTC");
}

const MON = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"];

/** Time-axis labels on one line, in UTC, as fine as the tick spacing needs. */
export function timeTicks(splits: number[], incr: number): string[] {
  return splits.map((s) => {
    const d = new Date(s * 1000);
    const day = `${d.getUTCDate()} ${MON[d.getUTCMonth()]}`;
    if (incr >= 28 * 86400) return `${MON[d.getUTCMonth()]} ${d.getUTCFullYear()}`;
    if (incr >= 86400) return day;
    const hm = `${String(d.getUTCHours()).padStart(2, "0")}:${String(d.getUTCMinutes()).padStart(2, "0")}`;
    return d.getUTCHours() === 0 && d.getUTCMinutes() === 0 ? day : hm;
  });
}

/** Bands, centre line and thresholds, drawn under everything. */
function drawBands(u: uPlot, s: ParamSeries) {
  const ctx = u.ctx;
  const { left, top, width, height } = u.bbox;
  const yTop = u.scales.y.max ?? 0;
  const yBot = u.scales.y.min ?? 0;
  ctx.save();
  ctx.beginPath();
  ctx.rect(left, top, width, height);
  ctx.clip();
  const px = (v: number) => u.valToPos(v, "y", true);
  const span = (a: number, b: number, fill: string, x0: number, x1: number) => {
    const y0 = px(Math.min(Math.max(a, yBot), yTop));
    const y1 = px(Math.min(Math.max(b, yBot), yTop));
    if (Math.abs(y1 - y0) < 0.5) return;
    ctx.fillStyle = fill;
    ctx.fillRect(x0, Math.min(y0, y1), x1 - x0, Math.abs(y1 - y0));
  };
  const n = s.segments.length;
  s.segments.forEach((seg, k) => {
    // Each segment reaches to the next one's start (or the plot's edges at the ends).
    const x0 = k === 0 ? left : u.valToPos(seg.from, "x", true);
    const x1 = k === n - 1 ? left + width : u.valToPos(s.segments[k + 1].from, "x", true);
    if (seg.watch && seg.alarm) {
      span(seg.watch[1], seg.alarm[1], COLORS.watch, x0, x1);
      span(seg.alarm[0], seg.watch[0], COLORS.watch, x0, x1);
      span(seg.alarm[1], yTop + Math.abs(yTop), COLORS.alarm, x0, x1);
      span(yBot - Math.abs(yBot), seg.alarm[0], COLORS.alarm, x0, x1);
    }
    const hline = (v: number, color: string, dash: number[]) => {
      if (v < yBot || v > yTop) return;
      const y = Math.round(px(v)) + 0.5;
      ctx.strokeStyle = color;
      ctx.setLineDash(dash);
      ctx.lineWidth = 1;
      ctx.beginPath();
      ctx.moveTo(x0, y);
      ctx.lineTo(x1, y);
      ctx.stroke();
    };
    if (seg.center !== null) hline(seg.center, COLORS.center, []);
    if (seg.watch) seg.watch.forEach((v) => hline(v, COLORS.watchLine, [3, 3]));
    if (seg.alarm) seg.alarm.forEach((v) => hline(v, COLORS.alarmLine, [6, 3]));
  });
  ctx.restore();
}

/** The trend line through each baseline's points (not across a baseline change). */
function drawLine(u: uPlot, s: ParamSeries) {
  const ctx = u.ctx;
  const breaks = new Set(s.breaks);
  ctx.save();
  ctx.beginPath();
  ctx.rect(u.bbox.left, u.bbox.top, u.bbox.width, u.bbox.height);
  ctx.clip();
  ctx.strokeStyle = COLORS.line;
  ctx.lineWidth = devicePixelRatio;
  ctx.lineJoin = "round";
  ctx.beginPath();
  let pen = false;
  for (let i = 0; i < s.x.length; i++) {
    if (breaks.has(i)) pen = false;
    const y = s.y[i];
    if (y === null) continue;
    const px = u.valToPos(s.x[i], "x", true);
    const py = u.valToPos(y, "y", true);
    if (pen) ctx.lineTo(px, py);
    else ctx.moveTo(px, py);
    pen = true;
  }
  ctx.stroke();
  ctx.restore();
}

/** ±1σ whiskers, drawn before the points so the points stay on top. */
function drawWhiskers(u: uPlot, s: ParamSeries) {
  const ctx = u.ctx;
  const [i0, i1] = [u.series[0].idxs?.[0] ?? 0, u.series[0].idxs?.[1] ?? s.x.length - 1];
  const dense = (i1 - i0) > u.bbox.width / (6 * devicePixelRatio);
  ctx.save();
  ctx.strokeStyle = COLORS.whisker;
  ctx.lineWidth = Math.max(1, devicePixelRatio);
  ctx.beginPath();
  for (let i = i0; i <= i1; i++) {
    const lo = s.lo[i];
    const hi = s.hi[i];
    if (lo === null || hi === null) continue;
    const x = Math.round(u.valToPos(s.x[i], "x", true)) + 0.5;
    const y0 = u.valToPos(lo, "y", true);
    const y1 = u.valToPos(hi, "y", true);
    if (Math.abs(y0 - y1) < 1) continue;
    ctx.moveTo(x, y0);
    ctx.lineTo(x, y1);
    if (!dense) {
      const c = 2.5 * devicePixelRatio;
      ctx.moveTo(x - c, y0);
      ctx.lineTo(x + c, y0);
      ctx.moveTo(x - c, y1);
      ctx.lineTo(x + c, y1);
    }
  }
  ctx.stroke();
  ctx.restore();
}

/** Baseline changes (vertical lines) and refused tests (× on the time axis). */
function drawMarks(u: uPlot, s: ParamSeries) {
  const ctx = u.ctx;
  const { top, height, left, width } = u.bbox;
  const dpr = devicePixelRatio;
  ctx.save();
  for (const b of s.baselineChanges) {
    const x = Math.round(u.valToPos(b.x, "x", true)) + 0.5;
    if (x < left || x > left + width) continue;
    // Mid-way between the last test of the old baseline and the first of the new one.
    ctx.strokeStyle = COLORS.baseline;
    ctx.setLineDash([4 * dpr, 3 * dpr]);
    ctx.lineWidth = 1.25 * dpr;
    ctx.beginPath();
    ctx.moveTo(x, top);
    ctx.lineTo(x, top + height);
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.fillStyle = COLORS.baseline;
    ctx.beginPath();
    ctx.moveTo(x - 4 * dpr, top);
    ctx.lineTo(x + 4 * dpr, top);
    ctx.lineTo(x, top + 6 * dpr);
    ctx.closePath();
    ctx.fill();
  }
  ctx.strokeStyle = COLORS.refused;
  ctx.lineWidth = 1.25 * dpr;
  const r = 3 * dpr;
  const y = top + height - 5 * dpr;
  ctx.beginPath();
  for (const t of s.refused) {
    const x = u.valToPos(t, "x", true);
    if (x < left || x > left + width) continue;
    ctx.moveTo(x - r, y - r);
    ctx.lineTo(x + r, y + r);
    ctx.moveTo(x + r, y - r);
    ctx.lineTo(x - r, y + r);
  }
  ctx.stroke();
  ctx.restore();
}

function countDrawn(u: uPlot): number {
  const ys = u.data[1] as (number | null)[];
  let n = 0;
  for (const v of ys) if (v !== null && v !== undefined) n++;
  return n;
}

export function TrendPlot({
  series,
  height = 170,
  syncKey,
  xRange,
  onDrawn,
  flag,
  forecast,
  clock,
}: {
  series: ParamSeries;
  /** The parameter's forecast: its time to alarm, or why there is none. */
  forecast?: Forecast;
  clock?: Clock;
  /** The parameter is to blame for the actuator's watch or alarm. */
  flag?: "watch" | "alarm";
  height?: number;
  syncKey: string;
  xRange: [number, number];
  onDrawn?: (param: string, points: number) => void;
}) {
  const box = useRef<HTMLDivElement>(null);
  const readout = useRef<HTMLSpanElement>(null);
  const fig = useRef<HTMLElement>(null);
  const onDrawnRef = useRef(onDrawn);
  onDrawnRef.current = onDrawn;
  const info = PARAM_INFO[series.param];

  useEffect(() => {
    const el = box.current;
    if (!el) return undefined;
    const s = series;
    const fmtY = (v: number) => (s.mode === "change" ? formatPct(v, Math.abs(v) < 10 ? 1 : 0) : formatNumber(v, 4));
    let first = true;
    const opts: uPlot.Options = {
      width: Math.max(200, el.clientWidth),
      height,
      tzDate: utc,
      legend: { show: false },
      padding: [10, 10, 0, 0],
      cursor: {
        sync: { key: syncKey, setSeries: false },
        points: { size: 8, fill: COLORS.point },
        drag: { x: false, y: false },
      },
      scales: {
        x: { time: true, range: () => [xRange[0], xRange[1]] },
        y: { range: () => [s.range[0], s.range[1]] },
      },
      axes: [
        {
          stroke: COLORS.axis,
          font: FONT,
          size: 30,
          grid: { stroke: COLORS.grid, width: 1 },
          ticks: { stroke: COLORS.grid, width: 1, size: 4 },
          space: 56,
          values: (_u, splits, _ax, _space, incr) => timeTicks(splits, incr),
        },
        {
          stroke: COLORS.axis,
          font: FONT,
          size: 56,
          grid: { stroke: COLORS.grid, width: 1 },
          ticks: { show: false },
          values: (_u, splits) => splits.map(fmtY),
        },
      ],
      series: [
        {},
        {
          label: s.param,
          stroke: COLORS.point,
          width: 1,
          paths: () => null,
          points: { show: true, size: s.points > 300 ? 3.5 : 5, stroke: COLORS.point, fill: COLORS.point, width: 1 },
        },
      ],
      hooks: {
        drawClear: [(u) => drawBands(u, s)],
        drawAxes: [
          (u) => {
            drawLine(u, s);
            drawWhiskers(u, s);
          },
        ],
        draw: [
          (u) => {
            drawMarks(u, s);
            const n = countDrawn(u);
            fig.current?.setAttribute("data-points", String(n));
            if (first) {
              first = false;
              onDrawnRef.current?.(s.param, n);
            }
          },
        ],
        setCursor: [
          (u) => {
            const r = readout.current;
            if (!r) return;
            const i = u.cursor.idx === null || u.cursor.idx === undefined ? null : nearestPoint(s.x, s.y, u.cursor.idx);
            if (i === null) {
              r.textContent = "";
              return;
            }
            // One decimal like the plot's header, the std, the baseline it is against, the status.
            const y = s.y[i] as number;
            const sd = (s.hi[i] as number) - y;
            const value = s.mode === "change" ? `${formatPct(y, 1)} ± ${formatPct(sd, 1, false)} vs baseline` : `${formatNumber(y, 4)} ± ${formatNumber(sd, 2)} ${s.unit}`;
            const status = s.status[i];
            r.textContent = `${formatDateTime(new Date(s.x[i] * 1000).toISOString())}: ${value}${status ? ` · ${status === "unknown" ? "no baseline" : status}` : ""}`;
          },
        ],
      },
    };
    const u = new uPlot(opts, [s.x, s.y] as uPlot.AlignedData, el);
    const ro = new ResizeObserver(() => {
      const w = Math.max(200, el.clientWidth);
      if (Math.abs(w - u.width) > 1) u.setSize({ width: w, height });
    });
    ro.observe(el);
    return () => {
      ro.disconnect();
      u.destroy();
    };
  }, [series, height, syncKey, xRange[0], xRange[1]]);

  const last = series.last;
  const lastText =
    last === null ? "no estimate" : series.mode === "change" ? formatPct(last.y) : formatNumber(last.y, 4);
  const caption =
    `${series.param} (${info.name}), ${series.mode === "change" ? "% change against baseline" : `in ${series.unit}`}: ` +
    `${series.points} accepted tests, latest ${lastText}${series.mode === "change" ? "" : ` ${series.unit}`}` +
    (series.baselineChanges.length ? `, ${series.baselineChanges.length} baseline change(s)` : "") +
    (series.refused.length ? `, ${series.refused.length} refused test(s)` : "");
  return (
    <figure
      class={`trend-plot${flag ? ` trend-flag trend-flag-${flag}` : ""}`}
      ref={fig}
      data-param={series.param}
      data-testid={`trend-${series.param}`}
    >
      <figcaption class="trend-head">
        <span class="trend-symbol">{series.param}</span>
        <span class="trend-name">
          {info.name} <span class="muted">[{series.unit}]</span>
        </span>
        {flag && <span class={`blame-tag blame-${flag}`}>to blame</span>}
        <span class="trend-last" title="latest accepted test">
          {lastText}
        </span>
      </figcaption>
      <div class="trend-readout" aria-hidden="true">
        <span ref={readout} />
      </div>
      <div class="trend-canvas" ref={box} role="img" aria-label={caption} />
      {forecast && <TrendForecast f={forecast} clock={clock} param={series.param} />}
    </figure>
  );
}

function TrendForecast({ f, clock, param }: { f: Forecast; clock?: Clock; param: string }) {
  const t = forecastText(f, clock, false);
  return (
    <p class="trend-forecast" data-testid={`forecast-${param}`} data-state={f.state}>
      {f.state === "estimate" ? (
        <>
          Time to alarm <b>{t.main}</b>
          {t.service && <span class="muted"> ({t.service})</span>}
        </>
      ) : f.state === "alarm" ? (
        <>At alarm.</>
      ) : (
        <>No time to alarm: {t.reason}.</>
      )}
    </p>
  );
}

export interface SignalLine {
  label: string;
  values: number[];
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
  t: number[];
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
