/** The fleet page's state in the URL (so refresh, links and back/forward keep the user's place). */

import { STATUSES, isStatus, type Status } from "./status";

export const SORT_FIELDS = [
  "health",
  "actuator_id",
  "name",
  "status",
  "worst_change_pct",
  "last_test_at",
  "open_alarms",
] as const;
export type SortField = (typeof SORT_FIELDS)[number];
/** What GET /api/v1/actuators takes as `sort` (an enum in the API). */
export type ApiSort = "health" | `${"" | "-"}${Exclude<SortField, "health">}`;

/** Fields whose first click sorts descending (the biggest or newest first is what one wants). */
const DESC_FIRST: ReadonlySet<string> = new Set(["worst_change_pct", "last_test_at", "open_alarms"]);

export const PAGE_SIZES = [25, 50, 100, 200] as const;
export const DEFAULT_PAGE_SIZE = 50;

export interface FleetQuery {
  q: string;
  status: Status[];
  /** Only the actuators of this model ("" for every one). */
  model: string;
  /** A field, "-field" for descending, or "health". */
  sort: string;
  page: number;
  pageSize: number;
}

export const DEFAULT_FLEET_QUERY: FleetQuery = {
  q: "",
  status: [],
  model: "",
  sort: "health",
  page: 1,
  pageSize: DEFAULT_PAGE_SIZE,
};

/** A model name the API admits (its `model` pattern); anything else is dropped from the URL. */
const MODEL_RE = /^[A-Za-z0-9._:+ -]{1,64}$/;

function validSort(s: string | null): string {
  if (!s) return "health";
  const key = s.replace(/^-/, "");
  return (SORT_FIELDS as readonly string[]).includes(key) && key !== "health" ? s : "health";
}

export function parseFleetQuery(params: URLSearchParams): FleetQuery {
  const status = params
    .getAll("status")
    .flatMap((s) => s.split(","))
    .filter(isStatus);
  const page = Math.max(1, Math.floor(Number(params.get("page")) || 1));
  const size = Number(params.get("size"));
  return {
    q: (params.get("q") ?? "").slice(0, 100),
    status: STATUSES.filter((s) => status.includes(s)),
    model: MODEL_RE.test(params.get("model") ?? "") ? (params.get("model") as string) : "",
    sort: validSort(params.get("sort")),
    page,
    pageSize: (PAGE_SIZES as readonly number[]).includes(size) ? size : DEFAULT_PAGE_SIZE,
  };
}

/** The query as URL parameters, defaults left out. */
export function fleetQueryToParams(q: FleetQuery): URLSearchParams {
  const p = new URLSearchParams();
  if (q.q.trim()) p.set("q", q.q.trim());
  if (q.status.length) p.set("status", q.status.join(","));
  if (q.model) p.set("model", q.model);
  if (q.sort !== "health") p.set("sort", q.sort);
  if (q.page > 1) p.set("page", String(q.page));
  if (q.pageSize !== DEFAULT_PAGE_SIZE) p.set("size", String(q.pageSize));
  return p;
}

/** The GET /api/v1/actuators query of a page. */
export function fleetApiQuery(q: FleetQuery): {
  q?: string;
  status?: Status[];
  model?: string;
  sort: ApiSort;
  limit: number;
  offset: number;
} {
  return {
    ...(q.q.trim() ? { q: q.q.trim() } : {}),
    ...(q.status.length ? { status: q.status } : {}),
    ...(q.model ? { model: q.model } : {}),
    sort: q.sort as ApiSort, // parseFleetQuery admits only these
    limit: q.pageSize,
    offset: (q.page - 1) * q.pageSize,
  };
}

/** Clicking a column header: first direction, then the other, then back to health order. */
export function nextSort(current: string, field: string): string {
  const first = DESC_FIRST.has(field) ? `-${field}` : field;
  const second = DESC_FIRST.has(field) ? field : `-${field}`;
  if (current === first) return second;
  if (current === second) return "health";
  return first;
}

/** The aria-sort value of a column under a sort. */
export function ariaSort(current: string, field: string): "ascending" | "descending" | "none" {
  if (current === field) return "ascending";
  if (current === `-${field}`) return "descending";
  return "none";
}

/** Toggle a status in the filter, keeping the health order of the list. */
export function toggleStatus(list: Status[], s: Status): Status[] {
  const set = new Set(list);
  if (set.has(s)) set.delete(s);
  else set.add(s);
  return STATUSES.filter((x) => set.has(x));
}

export function pageCount(count: number, pageSize: number): number {
  return Math.max(1, Math.ceil(count / pageSize));
}

/** "1–50 of 10,000". */
export function rangeLabel(page: number, pageSize: number, count: number, fmt: (n: number) => string): string {
  if (count === 0) return "0 of 0";
  const from = (page - 1) * pageSize + 1;
  const to = Math.min(count, page * pageSize);
  return `${fmt(from)}–${fmt(to)} of ${fmt(count)}`;
}
