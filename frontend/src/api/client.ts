/** The typed API client: openapi-fetch over the generated `schema.d.ts`, with problem-details errors.
 *
 * Every call throws an `ApiError` carrying the server's RFC 9457 `detail` (what to fix), or a
 * network error that says the backend could not be reached. The key (if any) is sent as
 * `Authorization: Bearer <key>`.
 */

import createClient, { type Middleware } from "openapi-fetch";
import type { components, paths } from "./schema";

type S = components["schemas"];
export type Actuator = S["ActuatorPublic"];
export type Actuators = S["ActuatorsPublic"];
export type Alarm = S["AlarmPublic"];
export type Alarms = S["AlarmsPublic"];
export type AlarmEvent = S["AlarmEventPublic"];
export type Analysis = S["AnalysisPublic"];
export type Baseline = S["BaselinePublic"];
export type Baselines = S["BaselinesPublic"];
export type FleetSummary = S["FleetSummary"];
export type TestRun = S["TestPublic"];
export type Tests = S["TestsPublic"];
export type TestRequest = S["TestRequestPublic"];
export type LoopTrend = S["LoopTrendPublic"];
export type Models = S["ModelsPublic"];
export type ModelDistribution = S["ModelDistributionPublic"];
export type LiveLoops = S["LiveLoopsPublic"];
export type Roles = S["RolesPublic"];
export type WhoAmI = S["WhoAmIPublic"];
export type ListActuatorsQuery = NonNullable<paths["/api/v1/actuators"]["get"]["parameters"]["query"]>;
export type ListAlarmsQuery = NonNullable<paths["/api/v1/alarms"]["get"]["parameters"]["query"]>;

/** Raw signals of one test with the identified model's current and speed (paper Fig. 9). */
export type RawSignals = S["RawSignalsPublic"];
/** A test's assessment against its baseline (GET /tests/{uid}: `health`). */
export type TestHealth = S["TestHealthPublic"];

export interface Problem {
  type?: string;
  title?: string;
  status?: number;
  detail?: string;
  errors?: { field: string; message: string }[];
}

/** A refused or failed request, with the server's own explanation. */
export class ApiError extends Error {
  readonly status: number;
  readonly title: string;
  readonly detail: string;
  readonly errors: { field: string; message: string }[];

  constructor(status: number, title: string, detail: string, errors: { field: string; message: string }[] = []) {
    super(detail);
    this.name = "ApiError";
    this.status = status;
    this.title = title;
    this.detail = detail;
    this.errors = errors;
  }

  /** True when the request never got an answer (server down, network). */
  get network(): boolean {
    return this.status === 0;
  }
}

function isProblem(x: unknown): x is Problem {
  return typeof x === "object" && x !== null && ("detail" in x || "title" in x);
}

/** An `ApiError` from a failed response and its parsed body (problem details or anything else). */
export function toApiError(status: number, statusText: string, body: unknown): ApiError {
  if (isProblem(body)) {
    const errors = Array.isArray(body.errors) ? body.errors : [];
    let detail = typeof body.detail === "string" && body.detail ? body.detail : "";
    if (!detail && errors.length) detail = errors.map((e) => `${e.field}: ${e.message}`).join("; ");
    const title = body.title ?? (statusText || `HTTP ${status}`);
    return new ApiError(status, title, detail || title, errors);
  }
  if (typeof body === "string" && body.trim() && body.length < 300) {
    return new ApiError(status, statusText || `HTTP ${status}`, body.trim());
  }
  return new ApiError(status, statusText || `HTTP ${status}`, `the server answered ${status} ${statusText}`.trim());
}

/** What the person can do about an error: a line to show under its detail. */
export function errorAdvice(err: ApiError, signedIn: boolean): string {
  if (err.network) return "Check that the backend (`ema serve`) is running and reachable, then retry.";
  if (err.status === 401)
    return signedIn
      ? "The key was not accepted: sign in again with a valid key (`ema keys create --role maintainer`)."
      : "Sign in with an API key (`ema keys create --role maintainer` on the server prints one).";
  if (err.status === 403) return "Sign in with a key whose role may do this (maintainer or admin).";
  if (err.status === 404) return "It may have been removed or renamed: go back to the fleet list.";
  if (err.status >= 500) return "A server fault: it was logged on the server; retry in a moment.";
  return "";
}

export function asApiError(e: unknown): ApiError {
  if (e instanceof ApiError) return e;
  if (e instanceof DOMException && e.name === "AbortError") return new ApiError(0, "Aborted", "the request was cancelled");
  const msg = e instanceof Error ? e.message : String(e);
  return new ApiError(0, "Network error", `cannot reach the server (${msg})`);
}

export interface ApiOptions {
  baseUrl?: string;
  /** The API key to send, read at each request (null: none). */
  getKey?: () => string | null;
  fetch?: typeof fetch;
}

type Result<T> = { data?: T; error?: unknown; response: Response };

async function unwrap<T>(p: Promise<Result<T>>): Promise<T> {
  let r: Result<T>;
  try {
    r = await p;
  } catch (e) {
    throw asApiError(e);
  }
  if (!r.response.ok) throw toApiError(r.response.status, r.response.statusText, r.error);
  return r.data as T;
}

/** The API, one method per operation the dashboard uses. */
export function createApi(opts: ApiOptions = {}) {
  const getKey = opts.getKey ?? (() => null);
  // JSON answers only: the raw signals also come as NPY, which the dashboard never asks for.
  const client = createClient<paths, "application/json">({
    baseUrl: opts.baseUrl ?? "",
    ...(opts.fetch ? { fetch: opts.fetch } : {}),
  });
  const auth: Middleware = {
    onRequest({ request }) {
      // A call may bring its own key (checking one at sign-in); otherwise the session's.
      const key = getKey();
      if (key && !request.headers.has("Authorization")) request.headers.set("Authorization", `Bearer ${key}`);
      return request;
    },
  };
  client.use(auth);
  const sig = (signal?: AbortSignal) => (signal ? { signal } : {});

  return {
    client,
    /** A file the API serves (an export), as a Blob, with the session's key. */
    download: async (path: string): Promise<Blob> => {
      const key = getKey();
      let r: Response;
      try {
        r = await (opts.fetch ?? fetch)(`${opts.baseUrl ?? ""}${path}`, { headers: key ? { Authorization: `Bearer ${key}` } : {} });
      } catch (e) {
        throw asApiError(e);
      }
      if (!r.ok) {
        let body: unknown = null;
        try {
          body = await r.json();
        } catch {
          body = null;
        }
        throw toApiError(r.status, r.statusText, body);
      }
      return r.blob();
    },
    listActuators: (query: ListActuatorsQuery, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/actuators", { params: { query }, ...sig(signal) })),
    getActuator: (id: string, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/actuators/{actuator_id}", { params: { path: { actuator_id: id } }, ...sig(signal) })),
    fleetSummary: (signal?: AbortSignal, headers?: Record<string, string>) =>
      unwrap(client.GET("/api/v1/fleet/summary", { params: { query: { worst: 0 } }, ...sig(signal), ...(headers ? { headers } : {}) })),
    listModels: (signal?: AbortSignal) => unwrap(client.GET("/api/v1/fleet/models", { ...sig(signal) })),
    getModel: (model: string, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/fleet/models/{model}", { params: { path: { model } }, ...sig(signal) })),
    listTests: (id: string, query: { limit?: number; offset?: number; accepted?: boolean }, signal?: AbortSignal) =>
      unwrap(
        client.GET("/api/v1/actuators/{actuator_id}/tests", {
          params: { path: { actuator_id: id }, query },
          ...sig(signal),
        }),
      ),
    trend: (id: string, limit = 1000, signal?: AbortSignal) =>
      unwrap(
        client.GET("/api/v1/actuators/{actuator_id}/trend", {
          params: { path: { actuator_id: id }, query: { limit } },
          ...sig(signal),
        }),
      ),
    getTest: (uid: string, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/tests/{test_uid}", { params: { path: { test_uid: uid } }, ...sig(signal) })),
    raw: (uid: string, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/tests/{test_uid}/raw", { params: { path: { test_uid: uid } }, ...sig(signal) })),
    loopTrend: (id: string, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/actuators/{actuator_id}/loop-trend", { params: { path: { actuator_id: id } }, ...sig(signal) })),
    listBaselines: (id: string, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/actuators/{actuator_id}/baselines", { params: { path: { actuator_id: id } }, ...sig(signal) })),
    rebaseline: (id: string, reason: string) =>
      unwrap(
        client.POST("/api/v1/actuators/{actuator_id}/baselines", {
          params: { path: { actuator_id: id } },
          body: { reason },
        }),
      ),
    /** Ask for a perturbation test (`test`) or a closed-loop identification test on the live loop (`loop`). */
    requestTest: (id: string, kind: "test" | "loop" = "test") =>
      unwrap(
        client.POST("/api/v1/actuators/{actuator_id}/test-requests", {
          params: { path: { actuator_id: id }, query: { kind } },
        }),
      ),
    testRequests: (id: string, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/test-requests", { params: { query: { actuator_id: id, limit: 500 } }, ...sig(signal) })),
    /** The roles of API keys and what each may do (the server's own table). */
    roles: (signal?: AbortSignal) => unwrap(client.GET("/api/v1/roles", { ...sig(signal) })),
    /** Who a key is: its name and role as the server knows them (`key`: this one, not the stored one). */
    whoami: (key?: string, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/auth/whoami", { ...sig(signal), ...(key ? { headers: { Authorization: `Bearer ${key}` } } : {}) })),
    /** The gateways that run this actuator's position loop now (none: no live view to offer). */
    liveLoops: (id: string, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/live-loops", { params: { query: { actuator_id: id } }, ...sig(signal) })),
    listAlarms: (query: ListAlarmsQuery, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/alarms", { params: { query }, ...sig(signal) })),
    alarmHistory: (alarmId: number, signal?: AbortSignal) =>
      unwrap(client.GET("/api/v1/alarms/{alarm_id}/history", { params: { path: { alarm_id: alarmId } }, ...sig(signal) })),
    ackAlarm: (alarmId: number, comment: string) =>
      unwrap(client.POST("/api/v1/alarms/{alarm_id}/ack", { params: { path: { alarm_id: alarmId } }, body: { comment } })),
  };
}

export type Api = ReturnType<typeof createApi>;
