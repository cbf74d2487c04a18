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
