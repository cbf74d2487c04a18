import { describe, expect, it } from "vitest";
import { countInWindow, formatRange, fullWindow, parseRange, windowOf } from "../src/lib/timeRange";

const DAY = 86_400;
// 60 daily tests, then 10 live ones a minute apart at the end (what the demo's live loop adds).
const T0 = Date.parse("2026-01-01T00:00:00Z") / 1000;
const x = [...Array.from({ length: 60 }, (_, i) => T0 + i * DAY), ...Array.from({ length: 10 }, (_, i) => T0 + 59 * DAY + 60 * (i + 1))];
const y = x.map((_, i) => (i === 3 ? null : i));

describe("time range of the trend plots", () => {
  it("reads and writes the URL's range= (presets, a dragged window, anything else is all)", () => {
    expect(parseRange(null)).toEqual({ preset: "all" });
    expect(parseRange("week")).toEqual({ preset: "week" });
    expect(parseRange("1767225600-1767312000")).toEqual({ from: 1767225600, to: 1767312000 });
    expect(parseRange("100-120")).toEqual({ preset: "all" }); // narrower than a minute
    expect(parseRange("yesterday")).toEqual({ preset: "all" });
    expect(formatRange({ preset: "all" })).toBeNull();
    expect(formatRange({ preset: "month" })).toBe("month");
    expect(formatRange({ from: 10.7, to: 99.2 })).toBe("10-100");
    expect(parseRange(formatRange({ from: 1000, to: 5000 }))).toEqual({ from: 1000, to: 5000 });
  });

  it("every test with a margin under 'all'", () => {
    const [lo, hi] = fullWindow(x);
    const span = x[x.length - 1] - x[0];
    expect(lo).toBeCloseTo(x[0] - 0.02 * span, 6);
    expect(hi).toBeCloseTo(x[x.length - 1] + 0.02 * span, 6);
    expect(windowOf({ preset: "all" }, x)).toEqual([lo, hi]);
    expect(fullWindow([T0])).toEqual([T0 - 3600, T0 + 3600]);
  });

  it("presets end at the newest test and hold the tests of that span", () => {
    const last = x[x.length - 1];
    const [lo, hi] = windowOf({ preset: "day" }, x);
    expect(lo).toBe(last - DAY);
    expect(hi).toBeCloseTo(last + 0.02 * DAY, 6);
    // the ten live tests and the daily one of that morning, nothing older
    expect(countInWindow(x, y, lo, hi)).toBe(11);
    const [wlo, whi] = windowOf({ preset: "week" }, x);
    expect(countInWindow(x, y, wlo, whi)).toBe(7 + 10);
    // a month is more than 60 days? no: 30 days of the 60
    const [mlo, mhi] = windowOf({ preset: "month" }, x);
    expect(countInWindow(x, y, mlo, mhi)).toBe(30 + 10);
  });

  it("a preset longer than the history shows all of it", () => {
    const short = x.slice(0, 3);
    expect(windowOf({ preset: "month" }, short)).toEqual(fullWindow(short));
  });

  it("a dragged window is shown as it is, and only its points count", () => {
    expect(windowOf({ from: T0, to: T0 + 5 * DAY }, x)).toEqual([T0, T0 + 5 * DAY]);
    expect(countInWindow(x, y, T0, T0 + 5 * DAY)).toBe(5); // 6 tests, one not plotted
  });
});
