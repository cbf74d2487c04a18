import { describe, expect, it } from "vitest";
import {
  DEFAULT_FLEET_QUERY,
  ariaSort,
  fleetApiQuery,
  fleetQueryToParams,
  nextSort,
  pageCount,
  parseFleetQuery,
  rangeLabel,
  toggleStatus,
} from "../src/lib/fleetQuery";
import { formatCount } from "../src/lib/format";
import { actuatorHref, href, parseHash } from "../src/lib/router";

describe("fleet query in the URL", () => {
  it("round-trips and leaves defaults out", () => {
    const q = { q: "tail 4", status: ["alarm", "watch"] as const, model: "EMA-L5 24V", sort: "-last_test_at", page: 3, pageSize: 100 };
    const p = fleetQueryToParams({ ...q, status: [...q.status] });
    expect(p.toString()).toBe("q=tail+4&status=alarm%2Cwatch&model=EMA-L5+24V&sort=-last_test_at&page=3&size=100");
    expect(parseFleetQuery(p)).toEqual({ ...q, status: ["alarm", "watch"] });
    expect(fleetQueryToParams(DEFAULT_FLEET_QUERY).toString()).toBe("");
  });
  it("refuses what the API would refuse", () => {
    const q = parseFleetQuery(new URLSearchParams("status=alarm,bogus&sort=password&page=-2&size=7&model=a/b"));
    expect(q).toEqual({ ...DEFAULT_FLEET_QUERY, status: ["alarm"] });
  });
  it("keeps statuses in health order whatever the URL says", () => {
    expect(parseFleetQuery(new URLSearchParams("status=ok&status=alarm")).status).toEqual(["alarm", "ok"]);
    expect(toggleStatus(["ok"], "alarm")).toEqual(["alarm", "ok"]);
    expect(toggleStatus(["alarm", "ok"], "alarm")).toEqual(["ok"]);
  });
  it("asks the API for one page", () => {
    expect(fleetApiQuery({ q: " 12 ", status: ["watch"], model: "L5", sort: "health", page: 3, pageSize: 50 })).toEqual({
      q: "12",
      status: ["watch"],
      model: "L5",
      sort: "health",
      limit: 50,
      offset: 100,
    });
    expect(fleetApiQuery(DEFAULT_FLEET_QUERY)).toEqual({ sort: "health", limit: 50, offset: 0 });
  });
});

describe("sorting by column", () => {
  it("cycles ascending, descending, back to health order", () => {
    expect(nextSort("health", "actuator_id")).toBe("actuator_id");
    expect(nextSort("actuator_id", "actuator_id")).toBe("-actuator_id");
    expect(nextSort("-actuator_id", "actuator_id")).toBe("health");
  });
  it("starts with the largest or newest first where that is what one wants", () => {
    expect(nextSort("health", "worst_change_pct")).toBe("-worst_change_pct");
    expect(nextSort("-worst_change_pct", "worst_change_pct")).toBe("worst_change_pct");
    expect(nextSort("worst_change_pct", "worst_change_pct")).toBe("health");
    expect(nextSort("actuator_id", "last_test_at")).toBe("-last_test_at");
  });
  it("says the direction to assistive technology", () => {
    expect(ariaSort("name", "name")).toBe("ascending");
    expect(ariaSort("-name", "name")).toBe("descending");
    expect(ariaSort("health", "name")).toBe("none");
  });
});

describe("pages", () => {
  it("counts and labels pages", () => {
    expect(pageCount(10000, 50)).toBe(200);
    expect(pageCount(0, 50)).toBe(1);
    expect(pageCount(51, 50)).toBe(2);
    expect(rangeLabel(200, 50, 10000, formatCount)).toBe("9,951–10,000 of 10,000");
    expect(rangeLabel(2, 50, 60, formatCount)).toBe("51–60 of 60");
    expect(rangeLabel(1, 50, 0, formatCount)).toBe("0 of 0");
  });
});

describe("hash routes", () => {
  it("parses the pages", () => {
    expect(parseHash("").name).toBe("fleet");
    expect(parseHash("#/").name).toBe("fleet");
    expect(parseHash("#/?status=alarm").name).toBe("fleet");
    const a = parseHash("#/actuators/EMA%3A0001?mode=absolute");
    expect(a).toMatchObject({ name: "actuator", id: "EMA:0001" });
    expect(a.params.get("mode")).toBe("absolute");
    expect(parseHash("#/alarms?state=cleared").name).toBe("alarms");
    expect(parseHash("#/nowhere")).toMatchObject({ name: "not-found", path: "/nowhere" });
  });
  it("builds links", () => {
    expect(actuatorHref("EMA 1")).toBe("#/actuators/EMA%201");
    expect(href("/alarms", { actuator: "EMA-0001" })).toBe("#/alarms?actuator=EMA-0001");
    expect(href("/")).toBe("#/");
  });
});
