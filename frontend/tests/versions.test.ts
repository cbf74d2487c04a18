import { describe, expect, it } from "vitest";
import { mixedVersionsText, trendVersions } from "../src/components/versions";
import type { Trend } from "../src/lib/trend";

function trend(versions: Record<string, number> | undefined): Trend {
  return {
    actuator_id: "EMA-T",
    status: "ok",
    t: [],
    test_uid: [],
    accepted: [],
    baseline_id: [],
    status_at_test: [],
    thresholds: { watch_pct: {}, alarm_pct: {} },
    baselines: [],
    parameters: {},
    analysis_version: [],
    clock: { rate: 1, label: "", demo: false },
    // an older backend's answer has no versions: what the dashboard must still read
    analysis_versions: versions as Record<string, number>,
  };
}

describe("analysis versions of a trend", () => {
  it("says nothing for one version or an older backend", () => {
    expect(mixedVersionsText(trend({ "2": 40 }))).toBeNull();
    expect(mixedVersionsText(trend(undefined))).toBeNull();
  });
  it("names every version with its count, in numeric order", () => {
    const t = trend({ "10": 1, "2": 3, "1": 5 });
    expect(trendVersions(t).map((v) => v.version)).toEqual(["1", "2", "10"]);
    expect(mixedVersionsText(t)).toBe("This trend mixes analysis versions 1 (5 tests), 2 (3 tests) and 10 (1 test)");
  });
});
