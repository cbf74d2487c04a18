/** Small building blocks shared by the pages. */

import "../styles/badges.css";
import "../styles/states.css";
import type { ComponentChildren, JSX } from "preact";
import { useEffect, useRef, useState } from "preact/hooks";
import { asApiError, errorAdvice, type ApiError } from "../api/client";
import { useApp } from "../context";
import {
  ALARM_STATE_LABEL,
  ALARM_STATE_SHORT,
  STATUS_GLYPH,
  STATUS_HINT,
  STATUS_LABEL,
  type AlarmState,
  type Severity,
  type Status,
} from "../lib/status";

/** Text with `code` spans (the advice lines name commands). */
export function RichText({ text }: { text: string }) {
  const parts = text.split("`");
  return <>{parts.map((p, i) => (i % 2 ? <code key={i}>{p}</code> : p))}</>;
}

export function StatusBadge({ status, large }: { status: Status; large?: boolean }) {
  return (
    <span class={`badge badge-${status}${large ? " badge-lg" : ""}`} title={STATUS_HINT[status]} data-status={status}>
      <span class="badge-glyph" aria-hidden="true">
        {STATUS_GLYPH[status]}
      </span>
      {STATUS_LABEL[status]}
    </span>
  );
}

export function SeverityBadge({ severity }: { severity: Severity }) {
  return <StatusBadge status={severity} />;
}

export function AlarmStateTag({ state }: { state: AlarmState }) {
  return (
    <span class={`state-tag state-${state}`} title={ALARM_STATE_LABEL[state]} data-state={state}>
      {ALARM_STATE_SHORT[state]}
    </span>
  );
}

export function ParamList({ params }: { params: string[] }) {
  if (!params.length) return <span class="muted">—</span>;
  return (
    <span class="param-list">
      {params.map((p) => (
        <span class="param-chip" key={p}>
          {p}
        </span>
      ))}
    </span>
  );
}

export function Spinner({ label = "Loading…" }: { label?: string }) {
  return (
    <div class="loading" role="status" aria-live="polite">
      <span class="spinner" aria-hidden="true" />
      {label}
    </div>
  );
}

/** What went wrong, in the server's words, what to do about it, and a way to retry. */
export function ErrorPanel({
  error,
  onRetry,
  what,
  compact,
}: {
  error: ApiError;
  onRetry?: () => void;
  what?: string;
  compact?: boolean;
}) {
  const { keys, signIn } = useApp();
  const advice = errorAdvice(error, keys.get() !== null);
  const needsKey = error.status === 401 || error.status === 403;
  return (
    <div class={`error-panel${compact ? " compact" : ""}`} role="alert" data-testid="error">
      <div class="error-title">
        <span aria-hidden="true">⚠</span> {what ? `${what}: ` : ""}
        {error.network ? "the backend did not answer" : `${error.title} (${error.status})`}
      </div>
      <p class="error-detail" data-testid="error-detail">
        <RichText text={error.detail} />
      </p>
      {advice && (
        <p class="error-advice">
          <RichText text={advice} />
        </p>
      )}
      {(onRetry || needsKey) && (
        <div class="error-actions">
          {needsKey && (
            <button type="button" class="btn btn-primary btn-sm" onClick={() => signIn(error.detail)}>
              Sign in
            </button>
          )}
          {onRetry && (
            <button type="button" class="btn btn-sm" onClick={onRetry}>
              Retry
            </button>
          )}
        </div>
      )}
    </div>
  );
}

export function EmptyState({ title, children, icon = "◌" }: { title: string; children?: ComponentChildren; icon?: string }) {
  return (
    <div class="empty" data-testid="empty">
      <div class="empty-icon" aria-hidden="true">
        {icon}
      </div>
      <h2 class="empty-title">{title}</h2>
      <div class="empty-body">{children}</div>
    </div>
  );
}

/** A shell command, with a copy button. */
export function Command({ children }: { children: string }) {
  const [copied, setCopied] = useState(false);
  return (
    <div class="command">
      <code>{children}</code>
      <button
        type="button"
        class="btn btn-ghost btn-sm"
        onClick={() => {
          void navigator.clipboard?.writeText(children).then(() => {
            setCopied(true);
            window.setTimeout(() => setCopied(false), 1500);
          });
        }}
      >
        {copied ? "Copied" : "Copy"}
      </button>
    </div>
  );
}

/** A modal dialog (native <dialog>: focus stays inside, Esc closes). */
export function Dialog({
  open,
  title,
  onClose,
  children,
  labelledBy,
  wide,
}: {
  open: boolean;
  title: string;
  onClose: () => void;
  children: ComponentChildren;
  labelledBy?: string;
  wide?: boolean;
}) {
  const ref = useRef<HTMLDialogElement>(null);
  const id = labelledBy ?? `dlg-${title.replace(/\W+/g, "-").toLowerCase()}`;
  useEffect(() => {
    const d = ref.current;
    if (!d) return;
    if (open && !d.open) d.showModal();
    if (!open && d.open) d.close();
  }, [open]);
  return (
    <dialog
      ref={ref}
      class={`dialog${wide ? " dialog-wide" : ""}`}
      aria-labelledby={id}
      onClose={onClose}
      onClick={(e: JSX.TargetedMouseEvent<HTMLDialogElement>) => {
        if (e.target === ref.current) onClose();
      }}
    >
      {open && (
        <div class="dialog-inner">
          <header class="dialog-head">
            <h2 id={id}>{title}</h2>
            <button type="button" class="btn btn-ghost btn-icon" aria-label="Close" onClick={onClose}>
              ✕
            </button>
          </header>
          {children}
        </div>
      )}
    </dialog>
  );
}

/** Time shown relative, with the exact instant on hover and for screen readers. */
export function Time({ iso, text }: { iso: string | null | undefined; text: string }) {
  if (!iso) return <span class="muted">{text}</span>;
  return (
    <time dateTime={iso} title={new Date(iso).toISOString().replace(".000Z", "Z")}>
      {text}
    </time>
  );
}

/** Download buttons for an export of the API (PNG, SVG, CSV...): fetched with the session's key. */
export function ExportButtons({ files, label }: { files: { path: string; name: string; text: string }[]; label: string }) {
  const { api } = useApp();
  const [error, setError] = useState<ApiError | null>(null);
  const save = async (path: string, name: string) => {
    setError(null);
    try {
      const blob = await api.download(path);
      const url = URL.createObjectURL(blob);
      const a = document.createElement("a");
      a.href = url;
      a.download = name;
      document.body.appendChild(a);
      a.click();
      a.remove();
      window.setTimeout(() => URL.revokeObjectURL(url), 10_000);
    } catch (e) {
      setError(asApiError(e));
    }
  };
  return (
    <div class="export" role="group" aria-label={label} data-testid="export">
      <span class="export-label muted small" aria-hidden="true">
        Export
      </span>
      {files.map((f) => (
        <button type="button" class="btn btn-ghost btn-sm" key={f.path} data-export={f.name} onClick={() => save(f.path, f.name)}>
          {f.text}
        </button>
      ))}
      {error && <ErrorPanel error={error} compact what="Not exported" />}
    </div>
  );
}
