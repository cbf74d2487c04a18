/** A model's distribution (GET /fleet/models/{model}) -> what the like-units card shows. */

import type { ModelDistribution } from "../api/client";
import { formatNumber } from "./format";
import { PARAM_INFO, PARAMS, type Param } from "./params";

/** One parameter's row: units with a value, median [SI], robust spread [% of the median], range [SI]. */
export interface ModelRow {
  param: Param;
  /** The SI unit of the median and the range (the API's, not the trend's display unit). */
  unit: string;
  units: string;
  median: string;
  spread: string;
  range: string;
}

/** The rows of the parameters the model has, in the usual order (R, L, D, J, Kt, Ke). */
export function modelRows(d: ModelDistribution): ModelRow[] {
  return PARAMS.filter((p) => d.parameters[p]).map((p) => {
    const q = d.parameters[p];
    return {
      param: p,
      unit: PARAM_INFO[p].unit,
      units: String(q.n),
      median: formatNumber(q.median, 4),
      // Qn as a share of the median: the unit-to-unit spread the outlier rule measures against.
      spread: `${formatNumber((100 * q.scale) / q.median, 2)} %`,
      range: `${formatNumber(q.min, 4)} – ${formatNumber(q.max, 4)}`,
    };
  });
}

/** The units flagged as outliers of their model, with the parameters that make them so. */
export function modelOutliers(d: ModelDistribution): { id: string; params: string[] }[] {
  return d.units.filter((u) => u.outlier).map((u) => ({ id: u.actuator_id, params: u.outlier_parameters }));
}
