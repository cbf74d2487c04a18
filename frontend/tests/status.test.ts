import { describe, expect, it } from "vitest";
import {
  ALARM_STATE_RANK,
  STATUSES,
  STATUS_GLYPH,
  STATUS_LABEL,
  compareHealth,
  eventLabel,
  faultLabel,
  isStatus,
  needsAck,
  whyLevel,
  whyParams,
  worse,
  type AlarmState,
  type Status,
} from "../src/lib/status";

describe("status order", () => {
  it("puts alarms first, then watch, no baseline, ok (the API's health sort)", () => {
    const fleet = [
      { actuator_id: "A", status: "ok" as Status, worst_change_pct: 1 },
      { actuator_id: "B", status: "alarm" as Status, worst_change_pct: 25 },
      { actuator_id: "C", status: "unknown" as Status, worst_change_pct: null },
      { actuator_id: "D", status: "watch" as Status, worst_change_pct: 8 },
      { actuator_id: "E", status: "alarm" as Status, worst_change_pct: 40 },
      { actuator_id: "F", status: "ok" as Status, worst_change_pct: 3 },
      { actuator_id: "G", status: "ok" as Status, worst_change_pct: null },
      { actuator_id: "H", status: "ok" as Status, worst_change_pct: 3 },
    ];
    expect([...fleet].sort(compareHealth).map((a) => a.actuator_id)).toEqual(["E", "B", "D", "C", "F", "H", "A", "G"]);
  });
  it("lists statuses worst first and names the worse of two", () => {
    expect(STATUSES).toEqual(["alarm", "watch", "unknown", "ok"]);
    expect(worse("ok", "watch")).toBe("watch");
    expect(worse("alarm", "watch")).toBe("alarm");
    expect(worse("unknown", "ok")).toBe("unknown");
  });
  it("never tells a status by colour alone: every one has its own word and shape", () => {
    const labels = new Set(STATUSES.map((s) => STATUS_LABEL[s]));
    const glyphs = new Set(STATUSES.map((s) => STATUS_GLYPH[s]));
    expect(labels.size).toBe(4);
    expect(glyphs.size).toBe(4);
  });
  it("recognises statuses", () => {
    expect(isStatus("watch")).toBe(true);
    expect(isStatus("bad")).toBe(false);
    expect(isStatus(undefined)).toBe(false);
  });
});

describe("alarm states", () => {
  it("asks for acknowledgement only where the API accepts one", () => {
    const states: AlarmState[] = ["active_unacknowledged", "active_acknowledged", "cleared_unacknowledged", "cleared"];
    expect(states.filter(needsAck)).toEqual(["active_unacknowledged", "cleared_unacknowledged"]);
  });
  it("orders by attention", () => {
    const order = (Object.keys(ALARM_STATE_RANK) as AlarmState[]).sort((a, b) => ALARM_STATE_RANK[a] - ALARM_STATE_RANK[b]);
    expect(order[0]).toBe("active_unacknowledged");
    expect(order[3]).toBe("cleared");
  });
  it("words faults and events", () => {
    expect(faultLabel("friction")).toBe("friction rising");
    expect(faultLabel("winding")).toBe("winding degrading");
    expect(faultLabel("something new")).toBe("something new");
    expect(faultLabel(null)).toBe("");
    expect(eventLabel("returned_to_normal")).toBe("Returned to normal");
    expect(eventLabel("some_new_kind")).toBe("Some new kind");
  });
});

describe("whyLevel (why this status, in words)", () => {
  const h = (change: number, level: "ok" | "watch" | "alarm", upWatch: number, upAlarm = 0) => ({
    change_pct: change,
    std_pct: 0.4,
    z: change / 0.4,
    cusum: { up_watch: upWatch, down_watch: 0, up_alarm: upAlarm, down_alarm: 0 },
    level,
  });
  it("explains an OK past its watch threshold by the evidence gathered", () => {
    expect(whyLevel("D", h(10.6, "ok", 2), 10, 20)).toBe(
      "D +10.6 %: beyond its ±10 % watch threshold but within its uncertainty (±0.4 %): watch evidence at 40 % of what a watch needs.",
    );
  });
  it("says a watch and an alarm are past their thresholds with confidence", () => {
    expect(whyLevel("D", h(12.3, "watch", 6), 10, 20)).toBe("D +12.3 %: past its ±10 % watch threshold with confidence.");
    expect(whyLevel("R", h(-11, "alarm", 10, 5), 5, 10)).toBe("R −11.0 %: past its ±10 % alarm threshold with confidence.");
  });
  it("says a small change is within its band", () => {
    expect(whyLevel("J", h(1.2, "ok", 0), 10, 20)).toBe("J +1.2 %: within its ±10 % watch band (watch evidence 0 %).");
  });
});

describe("whyParams (which parameters 'why this status' explains)", () => {
  const P = ["R", "L", "D", "J", "Kt", "Ke"];
  const watch = { R: 10, L: 10, D: 10, J: 10, Kt: 5, Ke: 5 };
  const h = (change: number, level: "ok" | "watch" | "alarm" = "ok") => ({
    change_pct: change,
    std_pct: 0.4,
    z: change / 0.4,
    cusum: {},
    level,
  });
  it("takes those not ok or past half their watch threshold", () => {
    expect(whyParams({ R: h(6), L: h(1), D: h(12, "watch"), J: h(0), Kt: h(0), Ke: h(0) }, P, watch)).toEqual(["R", "D"]);
  });
  it("else the one nearest its threshold, among those the test assessed", () => {
    expect(whyParams({ R: h(1), L: h(1), D: h(2), J: h(3), Kt: h(2), Ke: h(0) }, P, watch)).toEqual(["Kt"]);
    // a current-driven test assesses D and J only: never R (which it has not), even with no change
    expect(whyParams({ D: h(0), J: h(0) }, P, watch)).toEqual(["D"]);
    expect(whyParams({ D: h(1), J: h(-2) }, P, watch)).toEqual(["J"]);
  });
  it("none when the test assessed none", () => {
    expect(whyParams({}, P, watch)).toEqual([]);
  });
});
