import { describe, expect, it } from "vitest";
import {
  formatCount,
  formatDate,
  formatDateTime,
  formatDuration,
  formatNumber,
  formatParam,
  formatPct,
  formatRelative,
  formatTimeToAlarm,
  maskKey,
  signedChange,
} from "../src/lib/format";

const NB = "\u202f";

describe("formatPct", () => {
  it("signs and rounds", () => {
    expect(formatPct(29.98)).toBe(`+30.0${NB}%`);
    expect(formatPct(-2.04)).toBe(`\u22122.0${NB}%`);
    expect(formatPct(0)).toBe(`0.0${NB}%`);
    expect(formatPct(-0.04)).toBe(`0.0${NB}%`); // no "−0.0"
    expect(formatPct(5, 0, false)).toBe(`5${NB}%`);
  });
  it("shows a dash for missing values", () => {
    expect(formatPct(null)).toBe("—");
    expect(formatPct(undefined)).toBe("—");
    expect(formatPct(Number.NaN)).toBe("—");
  });
});

describe("numbers and parameters", () => {
  it("counts with separators", () => {
    expect(formatCount(10000)).toBe("10,000");
  });
  it("keeps significant digits and typesets the minus", () => {
    expect(formatNumber(0.00125, 3)).toBe("0.00125");
    expect(formatNumber(-12.3456, 3)).toBe("\u221212.3");
    expect(formatNumber(3e-4, 3)).toBe("3.00e\u22124");
    expect(formatNumber(-2.5e7, 2)).toBe("\u22122.5e7");
    expect(formatNumber(null)).toBe("—");
  });
  it("puts parameters in their display units", () => {
    expect(formatParam("L", 0.00125)).toBe(`1.250${NB}mH`);
    expect(formatParam("R", 1.0)).toBe(`1.000${NB}Ω`);
    expect(formatParam("D", 3.0e-4)).toBe(`3.000${NB}×10⁻⁴ N·m·s/rad`);
    expect(formatParam("Kt", 0.05)).toBe(`0.05000${NB}N·m/A`);
    expect(formatParam("J", undefined)).toBe("—");
  });
  it("signed change of the latest estimate against the baseline", () => {
    expect(signedChange({ D: 3.9e-4 }, { D: 3.0e-4 }, "D")).toBeCloseTo(30, 10);
    expect(signedChange({ R: 0.9 }, { R: 1 }, "R")).toBeCloseTo(-10, 10);
    expect(signedChange({ R: 0.9 }, { R: 0 }, "R")).toBeNull();
    expect(signedChange(null, { R: 1 }, "R")).toBeNull();
    expect(signedChange({ R: 1 }, { R: 1 }, null)).toBeNull();
  });
});

describe("times", () => {
  it("formats instants in UTC", () => {
    expect(formatDateTime("2026-09-24T06:00:00Z")).toBe("24 Sep 2026 06:00 UTC");
    expect(formatDateTime("2026-09-24T06:00:07Z", true)).toBe("24 Sep 2026 06:00:07 UTC");
    expect(formatDateTime("2026-09-24T23:30:00-02:00")).toBe("25 Sep 2026 01:30 UTC");
    expect(formatDateTime(null)).toBe("—");
    expect(formatDateTime("not a date")).toBe("—");
    expect(formatDate("2026-01-02T00:00:00Z")).toBe("2 Jan 2026");
  });
  it("says how long ago", () => {
    const now = Date.parse("2026-09-24T12:00:00Z");
    expect(formatRelative("2026-09-24T11:59:30Z", now)).toBe("just now");
    expect(formatRelative("2026-09-24T11:55:00Z", now)).toBe("5 min ago");
    expect(formatRelative("2026-09-24T09:00:00Z", now)).toBe("3 h ago");
    expect(formatRelative("2026-09-12T12:00:00Z", now)).toBe("12 d ago");
    expect(formatRelative("2026-01-01T00:00:00Z", now)).toBe("1 Jan 2026");
    expect(formatRelative(null, now)).toBe("never");
  });
  it("picks the unit that reads best for a duration", () => {
    expect(formatDuration(42)).toBe(`42${NB}s`);
    expect(formatDuration(90)).toBe(`2${NB}min`);
    expect(formatDuration(7200)).toBe(`2.0${NB}h`);
    expect(formatDuration(319801.9)).toBe(`3.7${NB}d`);
    expect(formatDuration(30 * 86400)).toBe(`4.3${NB}wk`);
    expect(formatDuration(2 * 365.25 * 86400)).toBe(`2.0${NB}yr`);
    expect(formatDuration(-5)).toBe(`0${NB}s`);
  });
  it("formats a time-to-alarm projection with its interval", () => {
    const tta = { parameter: "L", seconds: 319801.9, low_s: 228943.1, high_s: 434361.7, confidence: 0.99 };
    expect(formatTimeToAlarm(tta)).toBe(`3.7${NB}d (2.6–5.0${NB}d) · L`);
    expect(formatTimeToAlarm(tta, false)).toBe(`3.7${NB}d (2.6–5.0${NB}d)`);
    expect(formatTimeToAlarm({ seconds: 50000, low_s: 30000, high_s: 200000 }, false)).toBe(
      `13.9${NB}h (8.3${NB}h–2.3${NB}d)`,
    );
    expect(formatTimeToAlarm({ parameter: "D", seconds: 0 })).toBe("at threshold · D");
    expect(formatTimeToAlarm(null)).toBe("—");
  });
});

describe("keys", () => {
  it("masks a key, keeping its role prefix", () => {
    expect(maskKey("ema_ma_abcdefghijklmnop")).toBe("ema_ma_abcd…");
    expect(maskKey("short")).toBe("short");
  });
});
