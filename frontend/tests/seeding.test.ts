import { describe, expect, it } from "vitest";
import { fleetRefreshMs, SEEDING_REFRESH_MS, seedingText } from "../src/components/seeding";

describe("seedingText", () => {
  it("says how many of the history's tests are stored", () => {
    expect(seedingText({ done: 120, total: 360 })).toBe("Seeding history: 120 of 360 tests");
    expect(seedingText({ done: 0, total: 12_000 })).toMatch(/^Seeding history: 0 of 12.000 tests$/);
  });
});

describe("fleetRefreshMs", () => {
  it("refreshes faster while seeding, and never when refreshing is off or paused", () => {
    expect(fleetRefreshMs(15_000, false, false)).toBe(15_000);
    expect(fleetRefreshMs(15_000, false, true)).toBe(SEEDING_REFRESH_MS);
    expect(fleetRefreshMs(1_000, false, true)).toBe(1_000);
    expect(fleetRefreshMs(15_000, true, true)).toBeUndefined();
    expect(fleetRefreshMs(0, false, true)).toBeUndefined();
  });
});
