import { describe, expect, it } from "vitest";
import { ApiError, asApiError, createApi, errorAdvice, toApiError } from "../src/api/client";
import { KeyStore, asRole, offerAction, roleMay } from "../src/lib/auth";
import { initialRerunUrl, rerunLink } from "../src/lib/settings";

type Call = { url: string; method: string; auth: string | null; body: string | null };

/** A fetch that records requests and answers with the given responses in turn. */
function fakeFetch(...answers: (() => Response)[]) {
  const calls: Call[] = [];
  const f = async (input: RequestInfo | URL, init?: RequestInit) => {
    const req = input instanceof Request ? input : new Request(input, init);
    calls.push({
      url: req.url,
      method: req.method,
      auth: req.headers.get("Authorization"),
      body: req.method === "GET" ? null : await req.text(),
    });
    const next = answers.shift();
    if (!next) throw new TypeError("fetch failed");
    return next();
  };
  return { fetch: f as typeof fetch, calls };
}

const json = (status: number, body: unknown, type = "application/json") => () =>
  new Response(JSON.stringify(body), { status, headers: { "Content-Type": type } });

const PROBLEM = "application/problem+json";

describe("the typed client", () => {
  it("sends the key, the query and the body the API expects", async () => {
    const f = fakeFetch(json(200, { data: [], count: 0 }), json(200, { alarm_id: 7, state: "active_acknowledged" }));
    let key: string | null = "ema_ma_secret";
    const api = createApi({ baseUrl: "http://h:1", fetch: f.fetch, getKey: () => key });
    await api.listActuators({ status: ["alarm", "watch"], q: "tail", sort: "-worst_change_pct", limit: 50, offset: 100 });
    expect(f.calls[0].url).toBe(
      "http://h:1/api/v1/actuators?status=alarm&status=watch&q=tail&sort=-worst_change_pct&limit=50&offset=100",
    );
    expect(f.calls[0].auth).toBe("Bearer ema_ma_secret");
    key = null;
    const a = await api.ackAlarm(7, "brake inspection booked");
    expect(a.state).toBe("active_acknowledged");
    expect(f.calls[1]).toMatchObject({ url: "http://h:1/api/v1/alarms/7/ack", method: "POST", auth: null });
    expect(JSON.parse(f.calls[1].body!)).toEqual({ comment: "brake inspection booked" });
  });

  it("asks for a perturbation test by default and a closed-loop test with kind=loop", async () => {
    const req = { request_id: 3, actuator_id: "EMA-0001", kind: "loop", state: "pending" };
    const f = fakeFetch(json(201, { ...req, kind: "test" }), json(201, req));
    const api = createApi({ baseUrl: "http://h", fetch: f.fetch, getKey: () => "ema_ma_k" });
    expect((await api.requestTest("EMA-0001")).kind).toBe("test");
    expect((await api.requestTest("EMA-0001", "loop")).kind).toBe("loop");
    expect(f.calls.map((c) => [c.method, c.url])).toEqual([
      ["POST", "http://h/api/v1/actuators/EMA-0001/test-requests?kind=test"],
      ["POST", "http://h/api/v1/actuators/EMA-0001/test-requests?kind=loop"],
    ]);
  });

  it("lets a call bring its own key (checking a new key while signed in with another)", async () => {
    const f = fakeFetch(json(200, { count: 0, by_status: {}, open_alarms: {}, worst: [] }));
    const api = createApi({ baseUrl: "http://h", fetch: f.fetch, getKey: () => "ema_vi_old" });
    await api.fleetSummary(undefined, { Authorization: "Bearer ema_ma_new" });
    expect(f.calls[0].auth).toBe("Bearer ema_ma_new");
    expect(f.calls[0].url).toBe("http://h/api/v1/fleet/summary?worst=0");
  });

  it("turns a refusal into an ApiError with the server's detail", async () => {
    const detail = "ack alarm needs an API key (Authorization: Bearer <key>)";
    const f = fakeFetch(json(401, { type: "about:blank", title: "Authentication required", status: 401, detail }, PROBLEM));
    const api = createApi({ fetch: f.fetch, baseUrl: "http://h" });
    const err = await api.ackAlarm(1, "x").catch((e: unknown) => e);
    expect(err).toBeInstanceOf(ApiError);
    expect(err).toMatchObject({ status: 401, title: "Authentication required", detail, message: detail });
  });

  it("reports 422 field errors and a non-JSON failure", async () => {
    const f = fakeFetch(
      json(422, { title: "Invalid request", status: 422, detail: "", errors: [{ field: "comment", message: "too short" }] }, PROBLEM),
      () => new Response("upstream timed out", { status: 502, statusText: "Bad Gateway" }),
    );
    const api = createApi({ fetch: f.fetch, baseUrl: "http://h" });
    const e1 = (await api.ackAlarm(1, "").catch((e: unknown) => e)) as ApiError;
    expect(e1.detail).toBe("comment: too short");
    expect(e1.errors).toEqual([{ field: "comment", message: "too short" }]);
    const e2 = (await api.getActuator("X").catch((e: unknown) => e)) as ApiError;
    expect(e2.status).toBe(502);
    expect(e2.detail).toBe("upstream timed out");
  });

  it("says the backend could not be reached when the network fails", async () => {
    const f = fakeFetch();
    const api = createApi({ fetch: f.fetch, baseUrl: "http://h" });
    const err = (await api.fleetSummary().catch((e: unknown) => e)) as ApiError;
    expect(err.network).toBe(true);
    expect(err.detail).toMatch(/cannot reach the server/);
    expect(errorAdvice(err, false)).toMatch(/ema serve/);
  });

  it("encodes path parameters", async () => {
    const f = fakeFetch(json(200, { t: [] }));
    const api = createApi({ fetch: f.fetch, baseUrl: "http://h" });
    await api.trend("EMA/1 x", 1000);
    expect(f.calls[0].url).toBe("http://h/api/v1/actuators/EMA%2F1%20x/trend?limit=1000");
  });
});

describe("errors for people", () => {
  it("keeps problem details and falls back sensibly", () => {
    expect(toApiError(404, "Not Found", { title: "Not found", detail: "no alarm 9" })).toMatchObject({
      status: 404,
      detail: "no alarm 9",
    });
    expect(toApiError(500, "Internal Server Error", null).detail).toBe("the server answered 500 Internal Server Error");
    expect(toApiError(418, "", { title: "Teapot" }).detail).toBe("Teapot");
  });
  it("advises what to do", () => {
    const e = (s: number) => new ApiError(s, "t", "d");
    expect(errorAdvice(e(401), false)).toMatch(/Sign in/);
    expect(errorAdvice(e(401), true)).toMatch(/sign in again/);
    expect(errorAdvice(e(403), true)).toMatch(/maintainer/);
    expect(errorAdvice(e(503), true)).toMatch(/retry/);
    expect(errorAdvice(e(409), true)).toBe("");
  });
  it("wraps anything thrown", () => {
    expect(asApiError(new ApiError(409, "Conflict", "already")).status).toBe(409);
    expect(asApiError(new TypeError("Failed to fetch")).network).toBe(true);
  });
});

describe("the session key", () => {
  it("is kept in the given storage with the role the server gave it", () => {
    const m = new Map<string, string>();
    const storage = { getItem: (k: string) => m.get(k) ?? null, setItem: (k: string, v: string) => void m.set(k, v), removeItem: (k: string) => void m.delete(k) };
    const s = new KeyStore(storage);
    const seen: (string | null)[] = [];
    s.subscribe((k) => seen.push(k));
    expect(s.get()).toBeNull();
    expect(s.role()).toBeNull();
    s.set("  ema_ma_abc  ", "maintainer");
    expect(s.get()).toBe("ema_ma_abc");
    expect(s.role()).toBe("maintainer");
    const again = new KeyStore(storage); // a reload of the tab
    expect([again.get(), again.role()]).toEqual(["ema_ma_abc", "maintainer"]);
    // the role is the server's word, not the key's prefix
    s.set("ema_ma_xyz", "viewer");
    expect(s.role()).toBe("viewer");
    s.set("ema_ad_q", "public");
    expect(s.role()).toBeNull(); // not a role of keys: no actions offered
    expect(new KeyStore(storage).role()).toBeNull();
    s.set(null);
    expect(m.size).toBe(0);
    expect(s.role()).toBeNull();
    expect(seen).toEqual(["ema_ma_abc", "ema_ma_xyz", "ema_ad_q", null]);
  });
  it("asks the server who a key is", async () => {
    const f = fakeFetch(json(200, { name: "maintainer key 2", role: "maintainer", may: ["ack_alarm"] }), json(401, { status: 401, detail: "the API key is unknown or revoked" }, PROBLEM));
    const api = createApi({ baseUrl: "http://h:1", fetch: f.fetch, getKey: () => "ema_vi_stored" });
    expect((await api.whoami("ema_ma_new")).role).toBe("maintainer");
    expect(f.calls[0]).toMatchObject({ url: "http://h:1/api/v1/auth/whoami", method: "GET", auth: "Bearer ema_ma_new" });
    await expect(api.whoami("ema_ma_gone")).rejects.toMatchObject({ status: 401 });
  });
  it("tells roles of keys and what they may do", () => {
    expect(asRole("viewer")).toBe("viewer");
    expect(asRole("admin")).toBe("admin");
    expect(asRole("public")).toBeNull();
    expect(asRole(undefined)).toBeNull();
    const table = { data: [{ role: "viewer", key_prefix: "ema_vi_", may: [] }, { role: "maintainer", key_prefix: "ema_ma_", may: ["ack_alarm", "request_test"] }], count: 2 };
    expect(roleMay(table, "maintainer", "ack_alarm")).toBe(true);
    expect(roleMay(table, "viewer", "ack_alarm")).toBe(false);
    expect(roleMay(table, null, "ack_alarm")).toBe(false);
    expect(roleMay(undefined, "maintainer", "ack_alarm")).toBe(false); // the table not loaded yet
    expect(roleMay(table, "admin", "ack_alarm")).toBe(false); // a role the server does not list
  });
  it("offers an action by the table; without a table that could not be read, to any signed-in key", () => {
    const table = { data: [{ role: "viewer", key_prefix: "ema_vi_", may: [] }, { role: "maintainer", key_prefix: "ema_ma_", may: ["request_test"] }], count: 2 };
    expect(offerAction(table, false, "maintainer", "request_test")).toBe(true);
    expect(offerAction(table, false, "viewer", "request_test")).toBe(false);
    expect(offerAction(undefined, false, "maintainer", "request_test")).toBe(false); // loading
    // GET /roles failed (500, network): the server decides, and a 403 says why
    expect(offerAction(undefined, true, "maintainer", "request_test")).toBe(true);
    expect(offerAction(undefined, true, "viewer", "request_test")).toBe(true);
    expect(offerAction(undefined, true, null, "request_test")).toBe(false); // not signed in
  });
});

describe("the live-view link", () => {
  it("comes from ?rerun= first, then the stored setting", () => {
    const m = new Map<string, string>();
    const storage = { getItem: (k: string) => m.get(k) ?? null, setItem: (k: string, v: string) => void m.set(k, v) };
    expect(initialRerunUrl("", storage)).toBe("");
    expect(initialRerunUrl("?rerun=http%3A%2F%2Fgw%3A9090%2F", storage)).toBe("http://gw:9090/");
    expect(initialRerunUrl("", storage)).toBe("http://gw:9090/");
  });
  it("fills in the actuator and refuses non-http links", () => {
    expect(rerunLink("http://gw:9090/?actuator={actuator_id}", "EMA 1")).toBe("http://gw:9090/?actuator=EMA%201");
    expect(rerunLink("", "X")).toBeNull();
    expect(rerunLink("javascript:alert(1)", "X")).toBeNull();
  });
});
