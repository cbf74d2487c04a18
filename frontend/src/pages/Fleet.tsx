/** Fleet overview: summary by status, search, filter, sort, server-side pages, auto-refresh. */

import "../styles/fleet.css";
import type { JSX } from "preact";
import { useEffect, useLayoutEffect, useRef, useState } from "preact/hooks";
import type { Actuator } from "../api/client";
import { ModelDistributions } from "../components/models";
import { fleetRefreshMs, SeedingBanner } from "../components/seeding";
import { Command, EmptyState, ErrorPanel, ExportButtons, ParamList, Spinner, StatusBadge, Time } from "../components/ui";
import { useApp } from "../context";
import {
  ariaSort,
  fleetApiQuery,
  fleetQueryToParams,
  nextSort,
  PAGE_SIZES,
  pageCount,
  parseFleetQuery,
  rangeLabel,
  toggleStatus,
  type FleetQuery,
} from "../lib/fleetQuery";
import {
  formatCount,
  forecastText,
  type Forecast,
  formatDateTime,
  formatPct,
  formatRelative,
  signedChange,
  timeToAlarmParts,
  type TimeToAlarm,
} from "../lib/format";
import { useDebounced, useNow, useResource } from "../lib/hooks";
import { isParam } from "../lib/params";
import { actuatorHref, href, navigate, replaceHash } from "../lib/router";
import { STATUSES, STATUS_GLYPH, STATUS_HINT, STATUS_LABEL, faultLabel } from "../lib/status";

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

/** The orders of the column headers, as one menu: on a phone the table is cards, without headers. */
const SORT_CHOICES: [string, string][] = [
  ["health", "Health (alarms first)"],
  ["actuator_id", "Actuator id"],
  ["-worst_change_pct", "Worst change, largest first"],
  ["-last_test_at", "Last test, newest first"],
  ["last_test_at", "Last test, oldest first"],
  ["-open_alarms", "Open alarms, most first"],
  ["name", "Name"],
];

/** The like-units filter: the actuators of one model (absent while no actuator has a model). */
function ModelSelect({ model, models, onModel }: { model: string; models: string[]; onModel: (m: string) => void }) {
  if (!models.length && !model) return null;
  const list = model && !models.includes(model) ? [model, ...models] : models;
  return (
    <label class="model-select">
      <span>Model</span>
      <select value={model} onChange={(e: JSX.TargetedEvent<HTMLSelectElement>) => onModel(e.currentTarget.value)} data-testid="model-select">
        <option value="">Every model</option>
        {list.map((m) => (
          <option key={m} value={m}>
            {m}
          </option>
        ))}
      </select>
    </label>
  );
}

function SortSelect({ sort, onSort }: { sort: string; onSort: (s: string) => void }) {
  const known = SORT_CHOICES.some(([v]) => v === sort);
  return (
    <label class="sort-select">
      <span>Sort by</span>
      <select value={sort} onChange={(e: JSX.TargetedEvent<HTMLSelectElement>) => onSort(e.currentTarget.value)} data-testid="sort-select">
        {!known && <option value={sort}>{sort.replace(/^-/, "")}{sort.startsWith("-") ? ", descending" : ""}</option>}
        {SORT_CHOICES.map(([v, label]) => (
          <option key={v} value={v}>
            {label}
          </option>
        ))}
      </select>
    </label>
  );
}

function SortHeader({
  field,
  label,
  sort,
  onSort,
  num,
  short,
}: {
  field: string;
  label: string;
  short?: string;
  sort: string;
  onSort: (f: string) => void;
  num?: boolean;
}) {
  const dir = ariaSort(sort, field);
  return (
    <th scope="col" aria-sort={dir} class={num ? "num" : undefined}>
      <button type="button" class="sort" onClick={() => onSort(field)} data-testid={`sort-${field}`}>
        {short ? (
          <>
            <span class="label-long">{label}</span>
            <span class="label-short" aria-hidden="true">
              {short}
            </span>
          </>
        ) : (
          label
        )}
        <span class={`sort-arrow sort-${dir}`} aria-hidden="true">
          {dir === "ascending" ? "↑" : dir === "descending" ? "↓" : "↕"}
        </span>
      </button>
    </th>
  );
}

function FleetRow({ a, now }: { a: Actuator; now: number }) {
  // The API's worst change (from the health series) with the sign of latest against baseline.
  // The API's signed change of the worst parameter, against the baseline in use (the model's
  // while the actuator's own forms); from an older API, the sign of latest against baseline.
  const given = a.worst_parameter && isParam(a.worst_parameter) ? (a.change_pct?.[a.worst_parameter] ?? null) : null;
  const sign = given ?? signedChange(a.latest?.parameters, a.baseline?.parameters, a.worst_parameter);
  const shown = a.worst_change_pct ?? sign;
  const change = shown === null ? null : sign === null ? null : sign < 0 ? -Math.abs(shown) : Math.abs(shown);
  const tta: TimeToAlarm | null = a.time_to_alarm;
  const ttaParts = timeToAlarmParts(tta);
  const link = actuatorHref(a.actuator_id);
  return (
    <tr
      data-testid="fleet-row"
      data-actuator={a.actuator_id}
      data-status={a.status}
      class={`row-${a.status}`}
      onClick={(e) => {
        if ((e.target as HTMLElement).closest("a,button") || window.getSelection()?.toString()) return;
        navigate(link);
      }}
    >
      <td class="cell-status">
        <StatusBadge status={a.status} />
      </td>
      <td class="cell-actuator">
        <a href={link} class="actuator-link">
          {a.actuator_id}
        </a>
        {a.name && <span class="actuator-name">{a.name}</span>}
      </td>
      <td class="num" data-label="Worst change">
        {a.worst_parameter && shown !== null ? (
          <span class={`change change-${a.status}`}>
            {change !== null ? formatPct(change) : formatPct(shown, 1, false)}
            <span class="change-param">{a.worst_parameter}</span>
            {a.baseline_source === "model" && (
              <span class="change-source" title="against its model's fleet baseline while its own forms" data-testid="against-model">
                vs model
              </span>
            )}
          </span>
        ) : (
          <span class="muted">{a.status === "unknown" ? "baseline forming" : "—"}</span>
        )}
      </td>
      <td data-label="To blame">
        {a.blame.length ? (
          <span class="blame">
            <ParamList params={a.blame} />
            {a.fault && <span class="fault">{faultLabel(a.fault)}</span>}
          </span>
        ) : (
          <span class="muted">—</span>
        )}
      </td>
      <td data-label="Last test">
        <Time iso={a.last_test_at} text={formatRelative(a.last_test_at, now)} />
      </td>
      <td class="num" data-label="Open alarms">{a.open_alarms ? <span class="alarm-count">{a.open_alarms}</span> : <span class="muted">0</span>}</td>
      <td class="num" data-label="Time to alarm">
        {tta && ttaParts ? (
          <span class="tta" title={ttaTitle(tta)}>
            {ttaParts.main}
            <span class="tta-range">{ttaParts.range}</span>
            <span class="tta-param">{ttaParts.param}</span>
          </span>
        ) : (
          <NoForecast f={a.forecast} />
        )}
      </td>
    </tr>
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

/** Why there is no time to alarm, in two words (the reason in full on hover). */
function NoForecast({ f }: { f: Forecast | null | undefined }) {
  const t = forecastText(f);
  return (
    <span class="muted small" title={t.reason || undefined} data-forecast={f?.state}>
      {t.main}
    </span>
  );
}

function ttaTitle(t: TimeToAlarm): string {
  const conf = t.confidence ? `${Math.round(t.confidence * 100)} % interval` : "interval";
  return `Projected time from the last test until ${t.parameter ?? "a parameter"} reaches its alarm threshold (${conf} in brackets)`;
}

function Pager({
  query,
  count,
  pages,
  onPage,
  onSize,
}: {
  query: FleetQuery;
  count: number;
  pages: number;
  onPage: (p: number) => void;
  onSize: (n: number) => void;
}) {
  const page = Math.min(query.page, pages);
  return (
    <nav class="pager" aria-label="Pages of the fleet list">
      <span id="fleet-range" class="muted" data-testid="range">
        {rangeLabel(page, query.pageSize, count, formatCount)}
      </span>
      <div class="pager-buttons">
        <button type="button" class="btn btn-sm" disabled={page <= 1} onClick={() => onPage(1)} aria-label="First page">
          «
        </button>
        <button type="button" class="btn btn-sm" disabled={page <= 1} onClick={() => onPage(page - 1)} data-testid="prev">
          ‹ Previous
        </button>
        <span class="pager-page">
          Page {formatCount(page)} of {formatCount(pages)}
        </span>
        <button type="button" class="btn btn-sm" disabled={page >= pages} onClick={() => onPage(page + 1)} data-testid="next">
          Next ›
        </button>
        <button type="button" class="btn btn-sm" disabled={page >= pages} onClick={() => onPage(pages)} aria-label="Last page">
          »
        </button>
      </div>
      <label class="pager-size">
        Rows
        <select
          value={query.pageSize}
          onChange={(e: JSX.TargetedEvent<HTMLSelectElement>) => onSize(Number(e.currentTarget.value))}
        >
          {PAGE_SIZES.map((n) => (
            <option key={n} value={n}>
              {n}
            </option>
          ))}
        </select>
      </label>
    </nav>
  );
}

function RefreshStatus({
  period,
  updatedAt,
  now,
  paused,
  onPause,
  onRefresh,
  stale,
}: {
  period: number;
  updatedAt: number | undefined;
  now: number;
  paused: boolean;
  onPause: () => void;
  onRefresh: () => void;
  stale: boolean;
}) {
  const ago = updatedAt ? Math.max(0, Math.round((now - updatedAt) / 1000)) : null;
  return (
    <div class="refresh" data-testid="refresh" data-updated={updatedAt}>
      <span class={`refresh-dot${paused ? " paused" : ""}${stale ? " stale" : ""}`} aria-hidden="true" />
      <span class="muted small">
        {ago === null ? "Loading…" : ago < 5 ? "Updated just now" : `Updated ${ago < 60 ? `${ago} s` : `${Math.round(ago / 60)} min`} ago`}
        {!period ? " · auto-refresh off" : paused ? " · auto-refresh paused" : ` · refreshes every ${period / 1000} s`}
      </span>
      {period > 0 && (
        <button type="button" class="btn btn-ghost btn-sm" onClick={onPause} aria-pressed={paused}>
          {paused ? "Resume" : "Pause"}
        </button>
      )}
      <button type="button" class="btn btn-ghost btn-sm" onClick={onRefresh}>
        Refresh
      </button>
    </div>
  );
}

function NoActuators() {
  const origin = location.origin;
  return (
    <EmptyState title="No actuators yet" icon="⚙">
      <p>
        Actuators appear here when a gateway uploads their first perturbation test. On the server, make a key for the
        gateway, then start the gateway with it:
      </p>
      <Command>ema keys create --role gateway</Command>
      <Command>{`ema gateway --backend ${origin} --api-key KEY`}</Command>
      <p class="muted small">
        To try it without hardware, add <code>--simulate 12</code> for simulated actuators, or run <code>ema demo</code>.
        A maintenance system can also register actuators with <code>POST /api/v1/actuators</code>.
      </p>
    </EmptyState>
  );
}

