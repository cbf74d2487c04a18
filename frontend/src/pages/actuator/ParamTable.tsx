/** The latest estimates of the six parameters against the baseline, with their std. */

import type { Actuator } from "../../api/client";
import { formatParam, formatPct, signedChange } from "../../lib/format";
import { PARAMS, PARAM_INFO } from "../../lib/params";

export function ParamTable({ a }: { a: Actuator }) {
  const latest = a.latest!.parameters;
  const std = a.latest!.std;
  const base = a.baseline!.parameters!;
  return (
    <details class="param-details">
      <summary>Latest estimates against the baseline</summary>
      <div class="table-wrap">
        <table class="table table-compact table-cards param-table">
          <thead>
            <tr>
              <th scope="col">Parameter</th>
              <th scope="col" class="num">Latest</th>
              <th scope="col" class="num">± std</th>
              <th scope="col" class="num">Baseline</th>
              <th scope="col" class="num">Change</th>
            </tr>
          </thead>
          <tbody>
            {PARAMS.map((p) => (
              <tr key={p}>
                <th scope="row">
                  {p} <span class="muted">{PARAM_INFO[p].name}</span>
                </th>
                <td class="num" data-label="Latest">{formatParam(p, latest[p])}</td>
                <td class="num" data-label="± std">{formatParam(p, std[p], 2)}</td>
                <td class="num" data-label="Baseline">{formatParam(p, base[p])}</td>
                <td class="num" data-label="Change">{formatPct(signedChange(latest, base, p), 2)}</td>
              </tr>
            ))}
          </tbody>
        </table>
      </div>
    </details>
  );
}
