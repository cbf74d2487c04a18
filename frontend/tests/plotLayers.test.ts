import { describe, expect, it } from "vitest";
import { plotLayers, temperatureCount, temperatureRange } from "../src/lib/plotLayers";
import { paramSeries, type Trend } from "../src/lib/trend";

/** Four tests: one without a temperature, three at -10, 60 and 25 C (referred to 20 C). */
function trend(temps: (number | null)[] | undefined): Trend {
  return {
    actuator_id: "EMA-T",
    status: "ok",
    t: ["2026-01-01T00:00:00Z", "2026-01-02T00:00:00Z", "2026-01-03T00:00:00Z", "2026-01-04T00:00:00Z"],
    analysis_version: Array(4).fill("2"),
    analysis_versions: { "2": 4 },
    clock: { rate: 1, label: "plant clock", demo: false },
    test_uid: ["a", "b", "c", "d"],
    accepted: [true, true, true, true],
    baseline_id: [1, 1, 1, 1],
    status_at_test: ["ok", "ok", "ok", "ok"],
    thresholds: { watch_pct: { R: 5 }, alarm_pct: { R: 10 } },
    baselines: [{ baseline_id: 1, state: "active", since: "2026-01-01T00:00:00Z", reason: "", activated_at: null, parameters: { R: 1 } }],
    parameters: {
      R: {
        value: [1, 1.01, 0.99, 1],
        std: [0.01, 0.01, 0.01, 0.01],
        change_pct: [0, 1, -1, 0],
        std_pct: [1, 1, 1, 1],
        measured: [1, 0.88, 1.16, 1.02],
        measured_change_pct: [0, -12, 16, 2],
      },
    },
    ...(temps ? { temperature_c: temps, referred: temps.map((t) => t !== null) } : {}),
  };
}

describe("the trend plot's layers", () => {
  it("draws the temperature on its own axis when the tests carry one", () => {
    const s = paramSeries(trend([null, -10, 60, 25]), "R", "change");
    const p = plotLayers(s);
    expect(p.layers.map((l) => [l.key, l.scale])).toEqual([
      ["estimate", "y"],
      ["measured", "y"],
      ["temperature", "temp"],
    ]);
    // uPlot's columns: time, then one per layer, aligned with the tests.
    expect(p.data).toHaveLength(4);
    expect(p.data[0]).toEqual(s.x);
    expect(p.data[1]).toEqual([0, 1, -1, 0]);
    expect(p.data[2]).toEqual([null, -12, 16, 2]);
    expect(p.data[3]).toEqual([null, -10, 60, 25]);
    expect(temperatureCount(s)).toBe(3);
    // The axis holds every temperature with a 10 % margin of the half span (35 K).
    const [lo, hi] = p.temperatureRange as [number, number];
    expect(lo).toBeCloseTo(25 - 35 * 1.1, 9);
    expect(hi).toBeCloseTo(25 + 35 * 1.1, 9);
  });

  it("has no temperature layer nor axis without temperatures", () => {
    for (const temps of [undefined, [null, null, null, null]]) {
      const p = plotLayers(paramSeries(trend(temps), "R", "change"));
      expect(p.layers.map((l) => l.key)).toEqual(["estimate", "measured"]);
      expect(p.data).toHaveLength(3);
      expect(p.temperatureRange).toBeNull();
    }
  });

  it("joins the temperature line across tests without one (drawn without points, a lone value would vanish)", () => {
    // every other test has a temperature: without joining, no two neighbours have one, no line
    const p = plotLayers(paramSeries(trend([null, 20, null, 30]), "R", "change"));
    const temp = p.layers.find((l) => l.key === "temperature")!;
    expect(temp.values).toEqual([null, 20, null, 30]);
    expect(temp.spanGaps).toBe(true);
    expect(p.layers.find((l) => l.key === "measured")!.spanGaps).toBe(false);
  });

  it("keeps a temperature axis at least 10 K tall around one temperature", () => {
    expect(temperatureRange([null, 20, 20])).toEqual([20 - 5.5, 20 + 5.5]);
    expect(temperatureRange([NaN, null])).toBeNull();
  });
});
