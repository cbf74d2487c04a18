/** One actuator of the fleet table: status, worst change, blame, last test, alarms, time to alarm. */

import type { Actuator } from "../../api/client";
import { ParamList, StatusBadge, Time } from "../../components/ui";
import {
  forecastText,
  type Forecast,
  formatPct,
  formatRelative,
  signedChange,
  timeToAlarmParts,
  type TimeToAlarm,
} from "../../lib/format";
import { isParam } from "../../lib/params";
import { actuatorHref, navigate } from "../../lib/router";
import { faultLabel } from "../../lib/status";

export function FleetRow({ a, now }: { a: Actuator; now: number }) {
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
