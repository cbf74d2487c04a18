/** The actuator's tests, newest first, a page at a time (cards on a phone). */

import type { ApiError, TestRun } from "../../api/client";
import { ErrorPanel, Spinner, StatusBadge } from "../../components/ui";
import { formatDateTime } from "../../lib/format";

export const TESTS_PAGE = 15;

export function TestsTable({
  tests,
  count,
  error,
  page,
  selected,
  onPage,
  onSelect,
  onRetry,
}: {
  tests: TestRun[] | undefined;
  count: number;
  error: ApiError | undefined;
  page: number;
  selected: string | null;
  onPage: (p: number) => void;
  onSelect: (uid: string) => void;
  onRetry: () => void;
}) {
  if (error && !tests) return <ErrorPanel error={error} onRetry={onRetry} compact what="Tests" />;
  if (!tests) return <Spinner label="Loading tests…" />;
  if (count === 0) return <p class="muted">No tests yet.</p>;
  const pages = Math.max(1, Math.ceil(count / TESTS_PAGE));
  return (
    <>
      <div class="table-wrap">
        <table class="table table-compact tests-table table-cards" data-testid="tests-table">
          <thead>
            <tr>
              <th scope="col">Started</th>
              <th scope="col">Result</th>
              <th scope="col" class="num">
                R<sub>T</sub>
                <sup>2</sup>
              </th>
              <th scope="col">Status</th>
              <th scope="col">
                <span class="visually-hidden">Signals</span>
              </th>
            </tr>
          </thead>
          <tbody>
            {tests.map((t) => (
              <tr key={t.test_uid} data-testid="test-row" data-accepted={String(t.analysis.accepted)} aria-selected={selected === t.test_uid}>
                <td data-label="Started">{formatDateTime(t.started_at)}</td>
                <td data-label="Result">
                  {t.analysis.accepted ? (
                    <span class="tag tag-accepted">accepted</span>
                  ) : (
                    <>
                      <span class="tag tag-refused">refused</span>
                      <div class="refusal" data-testid="refusal">
                        {t.analysis.reasons.join("; ")}
                      </div>
                    </>
                  )}
                </td>
                <td class="num" data-label="Fit">{t.analysis.fit_percent.overall !== undefined ? `${t.analysis.fit_percent.overall.toFixed(1)} %` : "—"}</td>
                <td data-label="Status">{t.status ? <StatusBadge status={t.status} /> : <span class="muted">—</span>}</td>
                <td class="num cell-actions">
                  {t.raw_available ? (
                    <button
                      type="button"
                      class="btn btn-ghost btn-sm"
                      aria-pressed={selected === t.test_uid}
                      onClick={() => {
                        onSelect(t.test_uid);
                        document.getElementById("fit-h")?.scrollIntoView({ behavior: "smooth", block: "start" });
                      }}
                    >
                      Signals
                    </button>
                  ) : (
                    <span class="muted small" title="the raw signals were dropped by the retention policy">
                      expired
                    </span>
                  )}
                </td>
              </tr>
            ))}
          </tbody>
        </table>
      </div>
      {pages > 1 && (
        <div class="pager pager-small">
          <button type="button" class="btn btn-sm" disabled={page <= 1} onClick={() => onPage(page - 1)}>
            ‹ Newer
          </button>
          <span class="muted small">
            Page {page} of {pages}
          </span>
          <button type="button" class="btn btn-sm" disabled={page >= pages} onClick={() => onPage(page + 1)}>
            Older ›
          </button>
        </div>
      )}
    </>
  );
}
