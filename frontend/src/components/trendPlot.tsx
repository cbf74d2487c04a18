/** A trend small multiple in uPlot: bands, whiskers, baseline changes, refused tests, drag to zoom. */

import "../styles/trends.css";
import { useEffect, useLayoutEffect, useRef } from "preact/hooks";
import uPlot from "uplot";
import { forecastText, formatNumber, formatPct, type Clock, type Forecast } from "../lib/format";
import { PARAM_INFO } from "../lib/params";
import { countInWindow, MIN_ZOOM_S } from "../lib/timeRange";
import { plotLayers, temperatureCount, type PlotLayer } from "../lib/plotLayers";
import { nearestPoint, readoutText, type ParamSeries } from "../lib/trend";
import { COLORS, FONT, timeTicks, utc } from "./plotStyle";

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

/** A layer as a uPlot series: the estimates as points (the trend line is drawn by `drawLine`, not
 * across baseline changes), the as-measured values faint behind them, the temperature a faint line. */
function layerSeries(l: PlotLayer, s: ParamSeries): uPlot.Series {
  if (l.key === "estimate") {
    return {
      label: l.label,
      stroke: COLORS.point,
      width: 1,
      paths: () => null,
      points: { show: true, size: s.points > 300 ? 3.5 : 5, stroke: COLORS.point, fill: COLORS.point, width: 1 },
    };
  }
  if (l.key === "measured") {
    return {
      label: l.label,
      stroke: COLORS.asMeasured,
      width: 1,
      spanGaps: l.spanGaps,
      points: { show: true, size: 3, stroke: COLORS.asMeasured, fill: COLORS.asMeasured, width: 1 },
    };
  }
  return { label: l.label, scale: "temp", stroke: COLORS.temperature, width: 1, spanGaps: l.spanGaps, points: { show: false } };
}

/** The box's width: measured once per grid (`hint`), or here. */
function boxWidth(el: HTMLElement, hint?: { current: number | null }): number {
  if (hint?.current) return hint.current;
  const w = el.clientWidth;
  if (hint) hint.current = w;
  return w;
}

/** The points drawn in the plot's time window (a zoom hides the others). */
function countDrawn(u: uPlot): number {
  const xs = u.data[0] as number[];
  const ys = u.data[1] as (number | null)[];
  const lo = u.scales.x.min ?? -Infinity;
  const hi = u.scales.x.max ?? Infinity;
  return countInWindow(xs, ys, lo, hi);
}

export function TrendPlot({
  series,
  height = 170,
  syncKey,
  xRange,
  onZoom,
  onDrawn,
  flag,
  forecast,
  clock,
  widthHint,
}: {
  series: ParamSeries;
  /** The parameter's forecast: its time to alarm, or why there is none. */
  forecast?: Forecast;
  clock?: Clock;
  /** The parameter is to blame for the actuator's watch or alarm. */
  flag?: "watch" | "alarm";
  height?: number;
  syncKey: string;
  /** The time window shown [s since epoch]; the six plots share it. */
  xRange: [number, number];
  /** A window dragged on the plot [s], or null on a double-click (back to every test). */
  onZoom?: (window: [number, number] | null) => void;
  onDrawn?: (param: string, points: number) => void;
  /** The plot box's width [px] as the first plot of a grid measured it (the six boxes are equal):
   * the others reuse it instead of forcing the browser to lay the page out again each. */
  widthHint?: { current: number | null };
}) {
  const box = useRef<HTMLDivElement>(null);
  const readout = useRef<HTMLSpanElement>(null);
  const fig = useRef<HTMLElement>(null);
  const plot = useRef<uPlot | null>(null);
  // The window lives in a ref: a zoom moves the scale of the plot that is there, it does not
  // rebuild it.
  const view = useRef(xRange);
  view.current = xRange;
  const onDrawnRef = useRef(onDrawn);
  onDrawnRef.current = onDrawn;
  const onZoomRef = useRef(onZoom);
  onZoomRef.current = onZoom;
  const info = PARAM_INFO[series.param];

  // A layout effect: the plot is built and drawn before the browser paints the card, not a
  // frame (and a task) later, so the card never shows empty boxes first.
  useLayoutEffect(() => {
    const el = box.current;
    if (!el) return undefined;
    const s = series;
    const fmtY = (v: number) => (s.mode === "change" ? formatPct(v, Math.abs(v) < 10 ? 1 : 0) : formatNumber(v, 4));
    let first = true;
    const layers = plotLayers(s);
    const temp = layers.temperatureRange;
    const opts: uPlot.Options = {
      width: Math.max(200, boxWidth(el, widthHint)),
      height,
      tzDate: utc,
      legend: { show: false },
      padding: [10, temp ? 0 : 10, 0, 0],
      cursor: {
        sync: { key: syncKey, setSeries: false },
        points: { size: 8, fill: COLORS.point },
        // Drag along x to zoom; the grid applies the window to all six plots.
        drag: { x: true, y: false, setScale: false },
      },
      select: { show: true, left: 0, top: 0, width: 0, height: 0 },
      scales: {
        x: { time: true, range: () => [view.current[0], view.current[1]] },
        y: { range: () => [s.range[0], s.range[1]] },
        ...(temp ? { temp: { range: (): uPlot.Range.MinMax => [temp[0], temp[1]] } } : {}),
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
        // The temperature's own axis on the right, in its line's hue (the labels solid: they are text).
        ...(temp
          ? [
              {
                scale: "temp",
                side: 1,
                stroke: COLORS.temperatureAxis,
                font: FONT,
                size: 40,
                grid: { show: false },
                ticks: { show: false },
                values: (_u: uPlot, splits: number[]) => splits.map((v) => `${formatNumber(v, 2)}°`),
              } satisfies uPlot.Axis,
            ]
          : []),
      ],
      series: [{}, ...layers.layers.map((l) => layerSeries(l, s))],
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
        setSelect: [
          (u) => {
            const { left, width } = u.select;
            if (width <= 0) return;
            const lo = u.posToVal(left, "x");
            const hi = u.posToVal(left + width, "x");
            u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
            if (hi - lo >= MIN_ZOOM_S) onZoomRef.current?.([lo, hi]);
          },
        ],
        setCursor: [
          (u) => {
            const r = readout.current;
            if (!r) return;
            const i = u.cursor.idx === null || u.cursor.idx === undefined ? null : nearestPoint(s.x, s.y, u.cursor.idx);
            r.textContent = i === null ? "" : readoutText(s, i);
          },
        ],
      },
    };
    const u = new uPlot(opts, layers.data as uPlot.AlignedData, el);
    plot.current = u;
    const reset = () => onZoomRef.current?.(null);
    u.over.addEventListener("dblclick", reset);
    const ro = new ResizeObserver(() => {
      const w = Math.max(200, el.clientWidth);
      if (Math.abs(w - u.width) > 1) u.setSize({ width: w, height });
    });
    ro.observe(el);
    return () => {
      ro.disconnect();
      u.over.removeEventListener("dblclick", reset);
      plot.current = null;
      u.destroy();
    };
  }, [series, height, syncKey]);

  // A new window: move the scale (the range function reads `view`).
  useEffect(() => {
    plot.current?.setScale("x", { min: xRange[0], max: xRange[1] });
  }, [xRange[0], xRange[1]]);

  const last = series.last;
  const lastText =
    last === null ? "no estimate" : series.mode === "change" ? formatPct(last.y) : formatNumber(last.y, 4);
  const shown = countInWindow(series.x, series.y, xRange[0], xRange[1]);
  const temps = temperatureCount(series);
  const caption =
    `${series.param} (${info.name}), ${series.mode === "change" ? "% change against baseline" : `in ${series.unit}`}: ` +
    `${series.points} accepted tests${shown < series.points ? ` (${shown} in the window shown)` : ""}, latest ${lastText}${series.mode === "change" ? "" : ` ${series.unit}`}` +
    (series.baselineChanges.length ? `, ${series.baselineChanges.length} baseline change(s)` : "") +
    (series.refused.length ? `, ${series.refused.length} refused test(s)` : "") +
    (series.measured.some((v) => v !== null) ? ", tests with a temperature referred to 20 °C (as measured: faint)" : "") +
    (temps ? `, the winding temperature of ${temps} test(s) as a faint line on the right-hand axis in °C` : "");
  return (
    <figure
      class={`trend-plot${flag ? ` trend-flag trend-flag-${flag}` : ""}`}
      ref={fig}
      data-param={series.param}
      data-testid={`trend-${series.param}`}
      data-temperature-points={temps}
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
        <span ref={readout} data-testid={`readout-${series.param}`} />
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

