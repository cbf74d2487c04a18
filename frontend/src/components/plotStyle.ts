/** What the uPlot plots share: colours, font, UTC time axis. */

import uPlot from "uplot";

export const COLORS = {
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
  asMeasured: "rgba(100, 116, 139, 0.35)",
  model: "#d9480f",
  temperature: "rgba(194, 65, 12, 0.55)",
  /** The temperature axis' labels: the line's hue, solid, 5.2:1 on white (text needs 4.5:1). */
  temperatureAxis: "#c2410c",
};

export const FONT = '11px "Inter Variable", Inter, system-ui, sans-serif';

export function utc(ts: number): Date {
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

