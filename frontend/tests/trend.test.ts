import { describe, expect, it } from "vitest";
import { allSeries, baselineRuns, nearestPoint, paramSeries, pointCounts, readoutText, type Trend } from "../src/lib/trend";

const PARAM = (change: (number | null)[], value: (number | null)[], std: (number | null)[]) => ({
  value,
  std,
  change_pct: change,
  std_pct: std.map((s, i) => (s === null || value[i] === null ? null : (100 * s) / 3e-4)),
});

/** Five tests: two on baseline 1, one refused, two on baseline 2 (after a re-baseline). */
function sample(): Trend {
  const none = [null, null, null, null, null];
  const flat = { value: [1, 1, null, 1, 1], std: [0.01, 0.01, null, 0.01, 0.01], change_pct: [0, 0, null, 0, 0], std_pct: [1, 1, null, 1, 1] };
  return {
    actuator_id: "EMA-T",
    status: "ok",
    t: ["2026-01-01T00:00:00Z", "2026-01-02T00:00:00Z", "2026-01-03T00:00:00Z", "2026-01-04T00:00:00Z", "2026-01-05T00:00:00Z"],
    test_uid: ["a", "b", "c", "d", "e"],
    analysis_version: ["2", "2", "2", "2", "2"],
    analysis_versions: { "2": 5 },
    clock: { rate: 1, label: "", demo: false },
    accepted: [true, true, false, true, true],
    baseline_id: [1, 1, 1, 2, 2],
    status_at_test: ["ok", "ok", null, "unknown", "ok"],
    thresholds: {
      watch_pct: { R: 5, L: 5, D: 10, J: 10, Kt: 3, Ke: 3 },
      alarm_pct: { R: 10, L: 10, D: 20, J: 20, Kt: 6, Ke: 6 },
    },
    baselines: [
      { baseline_id: 1, state: "superseded", since: "1970-01-01T00:00:00Z", reason: "first tests", activated_at: null, parameters: { D: 3e-4, R: 1 } },
      { baseline_id: 2, state: "active", since: "2026-01-03T12:00:00Z", reason: "brake adjusted", activated_at: null, parameters: { D: 4e-4, R: 1 } },
    ],
    parameters: {
      R: flat,
      L: flat,
      D: PARAM([0, 10, null, 0, 2.5], [3e-4, 3.3e-4, null, 4e-4, 4.1e-4], [3e-6, 3e-6, null, 4e-6, 4e-6]),
      J: flat,
      Kt: flat,
      Ke: { ...flat, change_pct: none, value: none },
    },
  };
}

describe("trend transforms", () => {
  it("plots % change with ±1 std whiskers and skips refused tests", () => {
    const s = paramSeries(sample(), "D", "change");
    expect(s.x).toEqual([0, 1, 2, 3, 4].map((d) => Date.UTC(2026, 0, 1 + d) / 1000));
    expect(s.y).toEqual([0, 10, null, 0, 2.5]);
    expect(s.points).toBe(4);
    expect(s.lo[1]).toBeCloseTo(9, 10);
    expect(s.hi[1]).toBeCloseTo(11, 10);
    expect(s.lo[2]).toBeNull();
    expect(s.unit).toBe("%");
    expect(s.refused).toEqual([Date.UTC(2026, 0, 3) / 1000]);
    expect(s.last).toEqual({ y: 2.5, std: expect.closeTo(4 / 3, 10), x: Date.UTC(2026, 0, 5) / 1000 });
  });

  it("marks each baseline change mid-way between the tests on either side", () => {
    const s = paramSeries(sample(), "D", "change");
    expect(s.baselineChanges).toEqual([
      { x: (Date.UTC(2026, 0, 3) + Date.UTC(2026, 0, 4)) / 2000, baselineId: 2, reason: "brake adjusted" },
    ]);
    expect(s.segments.map((g) => g.baselineId)).toEqual([1, 2]);
    expect(s.breaks).toEqual([3]); // the line is not drawn from the old baseline's tests to the new one's
    expect(s.segments[0].to).toBe(s.segments[1].from);
  });

  it("draws the thresholds as symmetric bands around zero in % mode", () => {
    const s = paramSeries(sample(), "D", "change");
    expect(s.segments[0]).toMatchObject({ center: 0, watch: [-10, 10], alarm: [-20, 20] });
    // the range holds the alarm band (with a margin) and every whisker
    expect(s.range[0]).toBeLessThanOrEqual(-20);
    expect(s.range[1]).toBeGreaterThanOrEqual(20);
  });

  it("in absolute mode scales to display units and centres the bands on each baseline", () => {
    const s = paramSeries(sample(), "D", "absolute");
    expect(s.unit).toBe("×10⁻⁴ N·m·s/rad");
    expect(s.y[0]).toBeCloseTo(3, 10);
    expect(s.y[4]).toBeCloseTo(4.1, 10);
    expect(s.hi[4]! - s.y[4]!).toBeCloseTo(0.04, 10);
    const [a, b] = s.segments;
    expect(a.center).toBeCloseTo(3, 10);
    expect(a.watch![0]).toBeCloseTo(2.7, 10);
    expect(a.alarm![1]).toBeCloseTo(3.6, 10);
    expect(b.center).toBeCloseTo(4, 10);
    expect(b.alarm![0]).toBeCloseTo(3.2, 10);
  });

  it("copes with a parameter without values and a baseline without it", () => {
    const s = paramSeries(sample(), "Ke", "change");
    expect(s.points).toBe(0);
    expect(s.last).toBeNull();
    expect(Number.isFinite(s.range[0]) && Number.isFinite(s.range[1])).toBe(true);
    const abs = paramSeries(sample(), "J", "absolute");
    expect(abs.segments.every((g) => g.center === null && g.watch === null)).toBe(true);
  });

  it("gives six series sharing one time column, and their point counts", () => {
    const all = allSeries(sample(), "change");
    expect(all.map((s) => s.param)).toEqual(["R", "L", "D", "J", "Kt", "Ke"]);
    expect(new Set(all.map((s) => s.x)).size).toBe(1);
    expect(pointCounts(sample())).toEqual({ R: 4, L: 4, D: 4, J: 4, Kt: 4, Ke: 0 });
  });

  it("an empty trend has a sane range", () => {
    const t = sample();
    const empty: Trend = { ...t, t: [], test_uid: [], accepted: [], baseline_id: [], status_at_test: [] };
    const s = paramSeries(empty, "R", "change");
    expect(s.points).toBe(0);
    expect(s.segments).toEqual([]);
    expect(s.range).toEqual([-1, 1]);
  });

  it("groups consecutive tests by baseline", () => {
    expect(baselineRuns([1, 1, 2, 2, 2, null, 3])).toEqual([
      { start: 0, end: 1, id: 1 },
      { start: 2, end: 4, id: 2 },
      { start: 5, end: 5, id: null },
      { start: 6, end: 6, id: 3 },
    ]);
    expect(baselineRuns([])).toEqual([]);
  });
});

describe("nearestPoint (hover readout)", () => {
  const x = [0, 10, 20, 30, 31, 32];
  const y = [1, null, 2, null, null, null];
  it("is the index itself when it has a value", () => {
    expect(nearestPoint(x, y, 2)).toBe(2);
  });
  it("is the closer plotted neighbour in time, else the only one", () => {
    expect(nearestPoint(x, y, 1)).toBe(0); // tie: the earlier one
    expect(nearestPoint(x, [1, null, null, 2], 2)).toBe(3);
    expect(nearestPoint(x, y, 5)).toBe(2); // over the newest, unplotted tests
  });
  it("is null when nothing is plotted or the index is out of range", () => {
    expect(nearestPoint([0, 1], [null, null], 0)).toBeNull();
    expect(nearestPoint(x, y, 9)).toBeNull();
  });
});

describe("readoutText (hover readout)", () => {
  const plain = (t: string) => t.replace(/\s/g, " ");
  it("gives the time, value ± std, the baseline it is against and the status", () => {
    const d = paramSeries(sample(), "D", "change");
    expect(plain(readoutText(d, 1))).toBe("2 Jan 2026 00:00 UTC: +10.0 % ± 1.0 % · baseline 3 ×10⁻⁴ N·m·s/rad · ok");
    const abs = paramSeries(sample(), "D", "absolute");
    expect(plain(readoutText(abs, 4))).toBe("5 Jan 2026 00:00 UTC: 4.1 ± 0.04 ×10⁻⁴ N·m·s/rad · baseline 4 ×10⁻⁴ N·m·s/rad · ok");
    // the first test on the new baseline was assessed before that baseline was formed
    expect(plain(readoutText(d, 3))).toMatch(/· baseline 4 ×10⁻⁴ N·m·s\/rad · no baseline yet$/);
  });
});
