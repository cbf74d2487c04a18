/** Like units on the fleet page: per model, the distribution of each referred parameter over its
 * units (median, robust scale, range) and the units flagged as outliers of their model. */

import "../styles/like-units.css";
import type { ModelDistribution } from "../api/client";
import { useApp } from "../context";
import { useResource } from "../lib/hooks";
import { modelOutliers, modelRows } from "../lib/models";
import { actuatorHref } from "../lib/router";

/** The per-model section; nothing while no actuator has a model. */
export function ModelDistributions({ refreshMs }: { refreshMs?: number }) {
  const { api } = useApp();
  const models = useResource("models", (s) => api.listModels(s), { refreshMs });
  const list = models.data?.data ?? [];
  if (!list.length) return null;
  return (
    <section class="models" data-testid="models" aria-labelledby="models-title">
      <h2 id="models-title">Like units</h2>
      <p class="page-sub">
        Each model's parameters at 20 °C over its units: a unit more than 5 robust standard deviations from its siblings'
        median is an outlier, even while its own baseline is young.
      </p>
      {list.map((m) => (
        <ModelCard key={m.model} model={m.model} refreshMs={refreshMs} />
      ))}
    </section>
  );
}

function ModelCard({ model, refreshMs }: { model: string; refreshMs?: number }) {
  const { api } = useApp();
  const res = useResource(`model:${model}`, (s) => api.getModel(model, s), { refreshMs });
  const d: ModelDistribution | undefined = res.data;
  if (!d) return null;
  const outliers = modelOutliers(d);
  return (
    <div class="card" data-testid="model" data-model={model}>
      <h3>
        {model} <span class="muted small">{d.n_units} units</span>
      </h3>
      {/* A card per parameter on a phone, like the other tables: nothing scrolls sideways. */}
      <table class="table table-cards">
        <caption class="visually-hidden">{model}: each parameter at 20 °C over its units</caption>
        <thead>
          <tr>
            <th scope="col">Parameter</th>
            <th scope="col" class="num">Units</th>
            <th scope="col" class="num">Median</th>
            <th scope="col" class="num">Spread (robust)</th>
            <th scope="col" class="num">Range</th>
          </tr>
        </thead>
        <tbody>
          {modelRows(d).map((r) => (
            <tr key={r.param} data-param={r.param}>
              <th scope="row">
                {r.param} <span class="muted small">[{r.unit}]</span>
              </th>
              <td class="num" data-label="Units">
                {r.units}
              </td>
              <td class="num" data-label="Median">
                {r.median}
              </td>
              <td class="num" data-label="Spread (robust)">
                {r.spread}
              </td>
              <td class="num" data-label="Range">
                {r.range}
              </td>
            </tr>
          ))}
        </tbody>
      </table>
      <p data-testid="model-outliers">
        {outliers.length === 0
          ? "No outlier."
          : outliers.map((u, k) => (
              <span key={u.id}>
                {k > 0 ? ", " : "Outliers: "}
                <a href={actuatorHref(u.id)}>{u.id}</a> ({u.params.join(", ")})
              </span>
            ))}
      </p>
    </div>
  );
}
