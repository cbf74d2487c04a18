import { describe, expect, it } from "vitest";
import { paramSeries, readoutText, type Trend } from "../src/lib/trend";

/** Three tests: one without a temperature, two hot ones whose values are referred to 20 C. */
function hot(): Trend {
  const col = {
    value: [1.0, 1.01, 0.99],
    std: [0.01, 0.01, 0.01],
    change_pct: [0, 1, -1],
    std_pct: [1, 1, 1],
    measured: [1.0, 1.16, 0.88],
    measured_change_pct: [0, 16, -12],
  };
  return {
    actuator_id: "EMA-T",
    status: "ok",
    t: ["2026-01-01T00:00:00Z", "2026-01-02T00:00:00Z", "2026-01-03T00:00:00Z"],
    analysis_version: Array(3).fill("2"),
    analysis_versions: { "2": 3 },
    clock: { rate: 1, label: "plant clock", demo: false },
    test_uid: ["a", "b", "c"],
    accepted: [true, true, true],
    baseline_id: [1, 1, 1],
    status_at_test: ["ok", "ok", "ok"],
    thresholds: { watch_pct: { R: 5 }, alarm_pct: { R: 10 } },
    baselines: [{ baseline_id: 1, state: "active", since: "2026-01-01T00:00:00Z", reason: "", activated_at: null, parameters: { R: 1 } }],
    parameters: { R: col },
    temperature_c: [null, 60, -10],
    referred: [false, true, true],
  };
}

describe("trend with temperatures", () => {
  it("plots the referred values and keeps the as-measured ones only where they differ", () => {
    const s = paramSeries(hot(), "R", "change");
    expect(s.y).toEqual([0, 1, -1]);
    expect(s.measured).toEqual([null, 16, -12]);
    expect(s.temperature).toEqual([null, 60, -10]);
    // The y range holds the faint as-measured points too.
    expect(s.range[0]).toBeLessThanOrEqual(-12);
    expect(s.range[1]).toBeGreaterThanOrEqual(16);
  });

  it("in absolute units the as-measured values are scaled like the referred ones", () => {
    const s = paramSeries(hot(), "R", "absolute");
    expect(s.measured[1]).toBeCloseTo(1.16 * (s.y[1] as number) / 1.01, 9);
  });

  it("an older backend without temperatures draws nothing more", () => {
    const t = hot();
    delete t.temperature_c;
    delete t.referred;
    const s = paramSeries(t, "R", "change");
    expect(s.measured).toEqual([null, null, null]);
    expect(s.temperature).toEqual([null, null, null]);
  });
});

describe("trend of a unit judged against its model while its own baseline forms", () => {
  function forming(): Trend {
    const t = hot();
    t.baselines = [{ baseline_id: 1, state: "forming", since: "2026-01-01T00:00:00Z", reason: "", activated_at: null, parameters: null }];
    t.baseline_source = ["model", "model", "model"];
    t.model_baseline = { R: 0.98 };
    return t;
  }

  it("gives the model's baseline for the readout and the absolute bands", () => {
    const s = paramSeries(forming(), "R", "absolute");
    expect(s.baseline).toEqual([0.98, 0.98, 0.98]);
    expect(s.baselineSource).toEqual(["model", "model", "model"]);
    expect(s.segments[0].center).toBeCloseTo(0.98, 12);
    expect(s.segments[0].watch?.[1]).toBeCloseTo(0.98 * 1.05, 12);
    expect(readoutText(s, 1)).toMatch(/model's fleet baseline 0\.98 Ω/);
  });

  it("without a model's baseline a forming unit has none to compare with", () => {
    const t = forming();
    t.baseline_source = [null, null, null];
    t.model_baseline = null;
    const s = paramSeries(t, "R", "absolute");
    expect(s.baseline).toEqual([null, null, null]);
    expect(s.segments[0].center).toBeNull();
    expect(readoutText(s, 1)).toMatch(/no baseline/);
  });
});
