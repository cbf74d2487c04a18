/** The fleet table's controls: the model filter, the sort menu and headers, the pager, the refresh line. */

import type { JSX } from "preact";
import { ariaSort, PAGE_SIZES, rangeLabel, type FleetQuery } from "../../lib/fleetQuery";
import { formatCount } from "../../lib/format";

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
export function ModelSelect({ model, models, onModel }: { model: string; models: string[]; onModel: (m: string) => void }) {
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

export function SortSelect({ sort, onSort }: { sort: string; onSort: (s: string) => void }) {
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

export function SortHeader({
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

export function Pager({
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

export function RefreshStatus({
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
