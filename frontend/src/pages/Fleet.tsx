/** Fleet overview: summary by status, search, filter, sort, server-side pages, auto-refresh. */

import "../styles/fleet.css";
import type { JSX } from "preact";
import { useEffect, useLayoutEffect, useRef, useState } from "preact/hooks";
import { ModelDistributions } from "../components/models";
import { fleetRefreshMs, SeedingBanner } from "../components/seeding";
import { EmptyState, ErrorPanel, ExportButtons, Spinner } from "../components/ui";
import { useApp } from "../context";
import {
  fleetApiQuery,
  fleetQueryToParams,
  nextSort,
  pageCount,
  parseFleetQuery,
  toggleStatus,
  type FleetQuery,
} from "../lib/fleetQuery";
import { formatCount, formatDateTime } from "../lib/format";
import { useDebounced, useNow, useResource } from "../lib/hooks";
import { href, navigate, replaceHash } from "../lib/router";
import { STATUSES, STATUS_GLYPH, STATUS_HINT, STATUS_LABEL } from "../lib/status";
import { FleetRow } from "./fleet/FleetRow";
import { ModelSelect, Pager, RefreshStatus, SortHeader, SortSelect } from "./fleet/controls";
import { NoActuators } from "./fleet/NoActuators";

function setQuery(q: FleetQuery, push = false) {
  const h = href("/", fleetQueryToParams(q));
  if (push) navigate(h);
  else replaceHash(h);
}

export function FleetPage({ params }: { params: URLSearchParams }) {
  const { api, refreshMs: period } = useApp();
  const query = parseFleetQuery(params);
  const [search, setSearch] = useState(query.q);
  const debounced = useDebounced(search, 250);
  const [paused, setPaused] = useState(false);
  const now = useNow(5_000);

  // Typing updates the URL (and so the list) once the text settles; page 1 for a new search.
  useEffect(() => {
    if (debounced.trim() !== query.q) setQuery({ ...query, q: debounced, page: 1 });
  }, [debounced]);
  // Back/forward to another search puts its text in the box.
  useEffect(() => setSearch((s) => (s.trim() === query.q ? s : query.q)), [query.q]);

  const apiQuery = fleetApiQuery(query);
  const listKey = JSON.stringify(apiQuery);
  // While the history is being seeded (the demo) the page refreshes faster, to show it arrive.
  const [seeding, setSeeding] = useState(false);
  const refreshMs = fleetRefreshMs(period, paused, seeding);
  const list = useResource(`fleet:${listKey}`, (s) => api.listActuators(apiQuery, s), { refreshMs });
  const summary = useResource("summary", (s) => api.fleetSummary(s), { refreshMs });
  useEffect(() => setSeeding(Boolean(summary.data?.seeding)), [summary.data]);

  const filtered = query.q.trim() !== "" || query.status.length > 0 || query.model !== "";
  const models = useResource("models", (s) => api.listModels(s), { refreshMs });
  const data = list.data;
  const pages = data ? pageCount(data.count, query.pageSize) : 1;
  // A page past the end (the fleet shrank, or a hand-typed URL): go to the last one.
  useEffect(() => {
    if (data && query.page > pages) setQuery({ ...query, page: pages });
  }, [data, pages]);

  const tableRef = useRef<HTMLTableElement>(null);
  useLayoutEffect(() => {
    if (data && list.dataKey && !performance.getEntriesByName("ema:fleet-rendered").length) {
      performance.mark("ema:fleet-rendered");
      // After the browser has painted it (a frame, then a task): the first meaningful paint.
      requestAnimationFrame(() => window.setTimeout(() => performance.mark("ema:fleet-painted"), 0));
    }
  }, [data, list.dataKey]);

  const sortBy = (field: string) => setQuery({ ...query, sort: nextSort(query.sort, field), page: 1 }, true);

  const counts = summary.data?.by_status;
  const total = summary.data?.count;

  return (
    <div class="fleet">
      <div class="page-head">
        <div>
          <h1>Fleet overview</h1>
          <p class="page-sub">
            Health of every actuator from its latest perturbation tests against its baseline.
          </p>
        </div>
        <RefreshStatus
          period={period}
          updatedAt={list.updatedAt}
          now={now}
          paused={paused}
          onPause={() => setPaused((p) => !p)}
          onRefresh={() => {
            list.reload();
            summary.reload();
          }}
          stale={list.error !== undefined && data !== undefined}
        />
      </div>

      <SeedingBanner seeding={summary.data?.seeding} />

      <section class="summary" aria-label="Actuators by status (select to filter)">
        <div class="summary-total">
          <span class="summary-count" data-testid="total">
            {total === undefined ? "…" : formatCount(total)}
          </span>
          <span class="summary-label">actuators</span>
        </div>
        {STATUSES.map((s) => (
          <button
            type="button"
            key={s}
            class={`summary-card summary-${s}`}
            aria-pressed={query.status.includes(s)}
            title={`Show only “${STATUS_LABEL[s]}”: ${STATUS_HINT[s]}`}
            data-testid={`summary-${s}`}
            onClick={() => setQuery({ ...query, status: toggleStatus(query.status, s), page: 1 }, true)}
          >
            <span class="summary-glyph" aria-hidden="true">
              {STATUS_GLYPH[s]}
            </span>
            <span class="summary-count">{counts ? formatCount(counts[s] ?? 0) : "…"}</span>
            <span class="summary-label">{STATUS_LABEL[s]}</span>
          </button>
        ))}
      </section>

      <div class="toolbar" role="search" hidden={data !== undefined && data.count === 0 && !filtered}>
        <label class="search">
          <span class="visually-hidden">Search actuators by id or name</span>
          <svg class="search-icon" viewBox="0 0 16 16" aria-hidden="true">
            <circle cx="7" cy="7" r="4.5" />
            <path d="M10.5 10.5 14 14" />
          </svg>
          <input
            type="search"
            placeholder="Search id or name…"
            value={search}
            data-testid="search"
            onInput={(e: JSX.TargetedEvent<HTMLInputElement>) => setSearch(e.currentTarget.value)}
            onKeyDown={(e) => {
              if (e.key === "Enter") setQuery({ ...query, q: e.currentTarget.value, page: 1 });
            }}
          />
        </label>
        {query.status.length > 0 && (
          <span class="muted small" data-testid="filter-note">
            Showing {query.status.map((s) => STATUS_LABEL[s]).join(" and ")}
          </span>
        )}
        {filtered && (
          <button
            type="button"
            class="btn btn-ghost btn-sm"
            onClick={() => {
              setSearch("");
              setQuery({ ...query, q: "", status: [], model: "", page: 1 }, true);
            }}
          >
            Clear filters
          </button>
        )}
        <ModelSelect
          model={query.model}
          models={(models.data?.data ?? []).map((m) => m.model)}
          onModel={(model) => setQuery({ ...query, model, page: 1 }, true)}
        />
        <SortSelect sort={query.sort} onSort={(sort) => setQuery({ ...query, sort, page: 1 }, true)} />
        <ExportButtons label="Export the fleet table" files={[{ path: fleetCsvPath(apiQuery), name: "fleet.csv", text: "CSV" }]} />
      </div>

      {list.error && !data && <ErrorPanel error={list.error} onRetry={list.reload} what="The fleet could not be loaded" />}
      {list.error && data && (
        <p class="callout callout-warn" role="status">
          The last refresh failed ({list.error.detail}); showing the list from {formatDateTime(new Date(list.updatedAt ?? 0).toISOString(), true)}.
        </p>
      )}
      {!data && !list.error && <Spinner label="Loading the fleet…" />}

      {data && data.count === 0 && !filtered && !seeding && <NoActuators />}
      {data && data.count === 0 && filtered && (
        <EmptyState title="No actuator matches" icon="⌕">
          <p>
            Nothing {query.q ? <>matches “{query.q}”</> : null}
            {query.status.length ? <> with status {query.status.map((s) => STATUS_LABEL[s]).join(" or ")}</> : null}
            {query.model ? <> of model {query.model}</> : null}.
          </p>
          <button
            type="button"
            class="btn"
            onClick={() => {
              setSearch("");
              setQuery({ ...query, q: "", status: [], model: "", page: 1 }, true);
            }}
          >
            Clear filters
          </button>
        </EmptyState>
      )}

      {data && data.count > 0 && (
        <>
          <div class="table-wrap">
            <table
              class="table fleet-table table-cards"
              ref={tableRef}
              data-testid="fleet-table"
              data-query={list.dataKey?.replace(/^fleet:/, "")}
              data-ready={list.dataKey === `fleet:${listKey}` ? "true" : "false"}
              aria-busy={list.loading}
              aria-describedby="fleet-range"
            >
              <caption class="visually-hidden">
                Actuators, {query.sort === "health" ? "alarms first" : `sorted by ${query.sort.replace(/^-/, "")}`}
              </caption>
              <thead>
                <tr>
                  <SortHeader field="status" label="Status" sort={query.sort} onSort={sortBy} />
                  <SortHeader field="actuator_id" label="Actuator" sort={query.sort} onSort={sortBy} />
                  <SortHeader field="worst_change_pct" label="Worst change" short="Change" sort={query.sort} onSort={sortBy} num />
                  <th scope="col">To blame</th>
                  <SortHeader field="last_test_at" label="Last test" sort={query.sort} onSort={sortBy} />
                  <SortHeader field="open_alarms" label="Open alarms" short="Alarms" sort={query.sort} onSort={sortBy} num />
                  <th scope="col" class="num">
                    <span class="label-long">Time to alarm</span>
                    <span class="label-short" aria-hidden="true">To alarm</span>
                  </th>
                </tr>
              </thead>
              <tbody>
                {data.data.map((a) => (
                  <FleetRow key={a.actuator_id} a={a} now={now} />
                ))}
              </tbody>
            </table>
          </div>
          <Pager
            query={query}
            count={data.count}
            pages={pages}
            onPage={(page) => setQuery({ ...query, page }, true)}
            onSize={(pageSize) => setQuery({ ...query, pageSize, page: 1 }, true)}
          />
        </>
      )}
      <ModelDistributions refreshMs={refreshMs} />
    </div>
  );
}

/** GET /api/v1/fleet.csv with the table's filters and order (every page). */
function fleetCsvPath(q: { q?: string; status?: string[]; model?: string; sort: string }): string {
  const p = new URLSearchParams();
  if (q.q) p.set("q", q.q);
  for (const s of q.status ?? []) p.append("status", s);
  if (q.model) p.set("model", q.model);
  p.set("sort", q.sort);
  return `/api/v1/fleet.csv?${p.toString()}`;
}
