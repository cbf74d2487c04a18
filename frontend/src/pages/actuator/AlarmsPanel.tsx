/** The actuator's open alarms, each with its acknowledgement. */

import { useState } from "preact/hooks";
import type { Alarm, ApiError } from "../../api/client";
import { AckDialog } from "../../components/dialogs";
import { AlarmStateTag, ErrorPanel, ParamList, SeverityBadge } from "../../components/ui";
import { formatDateTime } from "../../lib/format";
import { href } from "../../lib/router";
import { ALARM_STATE_RANK, needsAck } from "../../lib/status";

export function AlarmsPanel({
  alarms,
  error,
  onRetry,
  onAcked,
}: {
  alarms: Alarm[] | undefined;
  error: ApiError | undefined;
  onRetry: () => void;
  onAcked: () => void;
}) {
  const [acking, setAcking] = useState<Alarm | null>(null);
  if (error && !alarms) return <ErrorPanel error={error} onRetry={onRetry} what="Alarms" compact />;
  if (!alarms || alarms.length === 0) return null;
  const sorted = [...alarms].sort((x, y) => ALARM_STATE_RANK[x.state] - ALARM_STATE_RANK[y.state]);
  const open = sorted.filter((x) => x.state !== "cleared");
  const closed = sorted.length - open.length;
  return (
    <section class="card alarms-card" aria-labelledby="act-alarms-h" data-testid="actuator-alarms">
      <div class="card-head">
        <h2 id="act-alarms-h">Alarms</h2>
        <a class="small" href={href("/alarms", { actuator: alarms[0].actuator_id })}>
          History{closed ? ` (${closed} closed)` : ""} →
        </a>
      </div>
      {open.length === 0 && <p class="muted">No open alarm.</p>}
      <ul class="alarm-list">
        {open.map((al) => (
          <li key={al.alarm_id} class="alarm-item" data-alarm={al.alarm_id} data-state={al.state}>
            <SeverityBadge severity={al.severity} />
            <div class="alarm-body">
              <div class="alarm-line">
                <b>{al.cause}</b> <ParamList params={al.parameters} /> <AlarmStateTag state={al.state} />
              </div>
              <div class="alarm-message">{al.message}</div>
              <div class="muted small">
                Raised {formatDateTime(al.raised_at)}
                {al.acknowledged_by && (
                  <>
                    {" "}
                    · acknowledged by {al.acknowledged_by}: “{al.comment}”
                  </>
                )}
              </div>
            </div>
            {needsAck(al.state) && (
              <button type="button" class="btn btn-primary btn-sm" onClick={() => setAcking(al)} data-testid="ack">
                Acknowledge…
              </button>
            )}
          </li>
        ))}
      </ul>
      <AckDialog
        alarm={acking}
        onClose={() => setAcking(null)}
        onDone={() => {
          setAcking(null);
          onAcked();
        }}
      />
    </section>
  );
}
