/** An actuator's model and temperature coefficients, for its page's stats: the coefficients in
 * use, those fitted from its own tests (flagged when far from the material's), and whether it is an
 * outlier of its model. */

import "../styles/like-units.css";
import type { Actuator } from "../api/client";
import { formatNumber } from "../lib/format";

export function ThermalStats({ a }: { a: Actuator }) {
  const th = a.thermal;
  const est = th?.estimated ?? {};
  const fitted = (name: "alpha_R" | "beta_K", label: string) => {
    const e = est[name];
    if (!e) return null;
    return (
      <span class={`stat-note${e.far_from_material ? " warn" : ""}`} data-testid={`fitted-${name}`} data-far={String(e.far_from_material)}>
        {label} fitted {formatNumber(1000 * e.value, 3)} ± {formatNumber(1000 * e.std, 2)} ‰/K
        {e.far_from_material ? ` — far from the material's ${formatNumber(1000 * e.material, 3)} ‰/K` : ""}
      </span>
    );
  };
  return (
    <>
      {a.model && (
        <div data-testid="model-stat" data-outlier={String(Boolean(a.outlier?.outlier))}>
          <dt>Model</dt>
          <dd>
            {a.model}
            {a.outlier?.outlier ? (
              <span class="stat-note warn">outlier of its model in {a.outlier.parameters.join(", ")}</span>
            ) : (
              a.outlier && (
                <span class="stat-note">
                  within its model's {a.outlier.n_units} unit{a.outlier.n_units === 1 ? "" : "s"}
                </span>
              )
            )}
          </dd>
        </div>
      )}
      {th && (
        <div data-testid="thermal-stat">
          <dt>Temperature coefficients</dt>
          <dd title="R(T) = R20 (1 + αR (T − 20)), Kt(T) = Ke(T) = K20 (1 + βK (T − 20))">
            αR {formatNumber(1000 * th.alpha_R, 3)}, βK {formatNumber(1000 * th.beta_K, 3)} ‰/K
            <span class="stat-note">{th.source === "material" ? "copper and NdFeB" : "set for this actuator"}</span>
            {fitted("alpha_R", "αR")}
            {fitted("beta_K", "βK")}
          </dd>
        </div>
      )}
    </>
  );
}
