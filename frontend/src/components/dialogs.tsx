/** The dialogs for actions: sign in, acknowledge an alarm, re-baseline, the live-view URL. */

import "../styles/dialogs.css";
import type { JSX } from "preact";
import { useState } from "preact/hooks";
import { asApiError, type Alarm, type ApiError } from "../api/client";
import { useApp } from "../context";
import { asRole } from "../lib/auth";
import { formatDateTime, maskKey } from "../lib/format";
import { ALARM_STATE_LABEL } from "../lib/status";
import { Dialog, ErrorPanel, ParamList, RichText, SeverityBadge } from "./ui";

/** Submit state of a form whose action may be refused by the server. */
function useSubmit<T>(action: () => Promise<T>, done: (r: T) => void) {
  const [busy, setBusy] = useState(false);
  const [error, setError] = useState<ApiError | null>(null);
  const submit = async (e?: Event) => {
    e?.preventDefault();
    setBusy(true);
    setError(null);
    try {
      const r = await action();
      done(r);
    } catch (err) {
      setError(asApiError(err));
    } finally {
      setBusy(false);
    }
  };
  return { busy, error, submit, setError };
}

export function SignInDialog({ open, reason, onClose }: { open: boolean; reason?: string; onClose: () => void }) {
  const { api, keys, notify } = useApp();
  const [key, setKey] = useState("");
  const { busy, error, submit } = useSubmit(
    async () => {
      // Ask the server who the key is: an unknown key is refused with 401, a known one has its role.
      const me = await api.whoami(key.trim());
      return { key: key.trim(), role: me.role };
    },
    ({ key: k, role }) => {
      keys.set(k, role);
      setKey("");
      notify(`Signed in${asRole(role) ? ` with a ${role} key` : ""}.`);
      onClose();
    },
  );
  return (
    <Dialog open={open} title="Sign in with an API key" onClose={onClose}>
      <form onSubmit={submit} class="form">
        {reason && (
          <p class="callout callout-warn" data-testid="signin-reason">
            <RichText text={reason} />
          </p>
        )}
        <p class="muted">
          Actions (acknowledge, re-baseline, request a test) need a key with the <b>maintainer</b> or <b>admin</b> role.
          The key is kept for this browser tab only and sent as <code>Authorization: Bearer</code>.
        </p>
        <label class="field">
          <span class="field-label">API key</span>
          <input
            type="password"
            name="api-key"
            autoComplete="off"
            spellcheck={false}
            required
            value={key}
            placeholder="ema_ma_…"
            onInput={(e: JSX.TargetedEvent<HTMLInputElement>) => setKey(e.currentTarget.value)}
            autoFocus
          />
          <span class="field-hint">
            Make one on the server: <code>ema keys create --role maintainer</code>
          </span>
        </label>
        {error && <ErrorPanel error={error} compact />}
        <div class="form-actions">
          <button type="button" class="btn" onClick={onClose}>
            Cancel
          </button>
          <button type="submit" class="btn btn-primary" disabled={busy || !key.trim()}>
            {busy ? "Checking…" : "Sign in"}
          </button>
        </div>
      </form>
    </Dialog>
  );
}

export function AckDialog({
  alarm,
  onClose,
  onDone,
}: {
  alarm: Alarm | null;
  onClose: () => void;
  onDone: (a: Alarm) => void;
}) {
  const { api, notify, changed } = useApp();
  const [comment, setComment] = useState("");
  const [touched, setTouched] = useState(false);
  const { busy, error, submit, setError } = useSubmit(
    () => api.ackAlarm(alarm!.alarm_id, comment.trim()),
    (a) => {
      notify(`Alarm ${a.alarm_id} on ${a.actuator_id} acknowledged.`);
      changed();
      setComment("");
      setTouched(false);
      onDone(a);
    },
  );
  const missing = !comment.trim();
  const close = () => {
    setError(null);
    setTouched(false);
    onClose();
  };
  return (
    <Dialog open={alarm !== null} title="Acknowledge alarm" onClose={close}>
      {alarm && (
        <form
          class="form"
          noValidate
          onSubmit={(e) => {
            e.preventDefault();
            setTouched(true);
            if (!missing) void submit();
          }}
        >
          <div class="ack-summary">
            <SeverityBadge severity={alarm.severity} />
            <div>
              <div class="ack-title">
                {alarm.actuator_id} · {alarm.cause} <ParamList params={alarm.parameters} />
              </div>
              <div class="muted small">
                {ALARM_STATE_LABEL[alarm.state]} · raised {formatDateTime(alarm.raised_at)}
              </div>
              <p class="ack-message">{alarm.message}</p>
            </div>
          </div>
          <label class="field">
            <span class="field-label">Comment (required)</span>
            <textarea
              name="comment"
              rows={3}
              maxLength={2000}
              required
              aria-invalid={touched && missing}
              aria-describedby="ack-comment-hint"
              placeholder="What is being done about it, e.g. “brake inspection booked for Monday”"
              value={comment}
              onInput={(e: JSX.TargetedEvent<HTMLTextAreaElement>) => setComment(e.currentTarget.value)}
              autoFocus
            />
            <span id="ack-comment-hint" class={`field-hint${touched && missing ? " field-error" : ""}`}>
              {touched && missing
                ? "Write a comment: the next person needs to know what is being done."
                : "Kept in the alarm's history with your key's name and the time."}
            </span>
          </label>
          {error && <ErrorPanel error={error} compact what="Not acknowledged" />}
          <div class="form-actions">
            <button type="button" class="btn" onClick={close}>
              Cancel
            </button>
            <button type="submit" class="btn btn-primary" disabled={busy}>
              {busy ? "Acknowledging…" : "Acknowledge"}
            </button>
          </div>
        </form>
      )}
    </Dialog>
  );
}

export function RebaselineDialog({
  actuatorId,
  open,
  onClose,
  onDone,
}: {
  actuatorId: string;
  open: boolean;
  onClose: () => void;
  onDone: () => void;
}) {
  const { api, notify, changed } = useApp();
  const [reason, setReason] = useState("");
  const { busy, error, submit, setError } = useSubmit(
    () => api.rebaseline(actuatorId, reason.trim()),
    (b) => {
      changed();
      notify(`A new baseline is forming for ${actuatorId} from the next ${b.tests_required} accepted tests.`);
      setReason("");
      onDone();
    },
  );
  const close = () => {
    setError(null);
    onClose();
  };
  return (
    <Dialog open={open} title={`Re-baseline ${actuatorId}`} onClose={close}>
      <form class="form" onSubmit={submit}>
        <p class="muted">
          After maintenance, the actuator's normal changes. A new baseline forms from the next accepted tests
          (five by default); until then its status is <b>No baseline</b> and its open alarms return to normal. The
          history is kept.
        </p>
        <label class="field">
          <span class="field-label">Reason (required)</span>
          <input
            type="text"
            name="reason"
            maxLength={2000}
            required
            placeholder="e.g. ballscrew replaced"
            value={reason}
            onInput={(e: JSX.TargetedEvent<HTMLInputElement>) => setReason(e.currentTarget.value)}
            autoFocus
          />
        </label>
        {error && <ErrorPanel error={error} compact what="Not re-baselined" />}
        <div class="form-actions">
          <button type="button" class="btn" onClick={close}>
            Cancel
          </button>
          <button type="submit" class="btn btn-primary" disabled={busy || !reason.trim()}>
            {busy ? "Starting…" : "Start a new baseline"}
          </button>
        </div>
      </form>
    </Dialog>
  );
}

export function RerunDialog({ open, onClose }: { open: boolean; onClose: () => void }) {
  const { rerunUrl, setRerunUrl, notify } = useApp();
  const [url, setUrl] = useState(rerunUrl);
  return (
    <Dialog open={open} title="Live Rerun view" onClose={onClose}>
      <form
        class="form"
        onSubmit={(e) => {
          e.preventDefault();
          setRerunUrl(url.trim());
          notify(url.trim() ? "Live view URL saved." : "Live view URL cleared.");
          onClose();
        }}
      >
        <p class="muted">
          The gateway serves the live view of the control loop and its sensor-fault flags. Give its viewer URL
          (<code>{"{actuator_id}"}</code> is replaced by the actuator shown). It can also be passed in the address as{" "}
          <code>?rerun=URL</code>.
        </p>
        <label class="field">
          <span class="field-label">Viewer URL</span>
          <input
            type="url"
            name="rerun-url"
            placeholder="http://gateway-host:9090/?url=rerun%2Bhttp://gateway-host:9876/proxy"
            value={url}
            onInput={(e: JSX.TargetedEvent<HTMLInputElement>) => setUrl(e.currentTarget.value)}
          />
        </label>
        <div class="form-actions">
          <button type="button" class="btn" onClick={onClose}>
            Cancel
          </button>
          <button type="submit" class="btn btn-primary">
            Save
          </button>
        </div>
      </form>
    </Dialog>
  );
}

export function KeyBadge({ keyValue }: { keyValue: string }) {
  return <code class="key-badge">{maskKey(keyValue)}</code>;
}
