import { describe, expect, it } from "vitest";
import type { ModelDistribution } from "../src/api/client";
import { modelOutliers, modelRows } from "../src/lib/models";
import { PARAM_INFO } from "../src/lib/params";

const M = "\u2212"; // the minus sign the page writes

/** Six units of one model: R and D known over all of them, one unit off in D. */
function dist(): ModelDistribution {
  const unit = (id: string, outlier: string[]) => ({
    actuator_id: id,
    status: "ok",
    value: { R: 0.5, D: 3e-4 },
    z: { R: 0.1, D: outlier.length ? 12.5 : 0.2 },
    outlier: outlier.length > 0,
    outlier_parameters: outlier,
  });
  return {
    model: "EMA-L5-24V",
    n_units: 6,
    n_with_values: 6,
    outlier_threshold: 5,
    min_units: 5,
    // Given out of order, D before R: the card keeps R, L, D, J, Kt, Ke.
    parameters: {
      D: { n: 6, median: 3.0e-4, scale: 9.0e-6, q25: 2.95e-4, q75: 3.05e-4, min: 2.9e-4, max: 4.2e-4 },
      R: { n: 5, median: 0.51234, scale: 0.0153702, q25: 0.5, q75: 0.52, min: 0.49, max: 0.53 },
    },
    units: [unit("EMA-0001", []), unit("EMA-0007", ["D"]), unit("EMA-0003", [])],
  };
}

describe("like units: a model's card", () => {
  it("shows each parameter's units, median, robust spread as % of the median and range", () => {
    expect(modelRows(dist())).toEqual([
      // 100 * 0.0153702 / 0.51234 = 3.0000 %; 4 significant digits for the values
      { param: "R", unit: "Ω", units: "5", median: "0.5123", spread: "3 %", range: "0.49 – 0.53" },
      // below 1e-3 the values are written in engineering form; 100 * 9e-6 / 3e-4 = 3 %
      { param: "D", unit: PARAM_INFO.D.unit, units: "6", median: "3.000e" + M + "4", spread: "3 %", range: "2.900e" + M + "4 – 4.200e" + M + "4" },
    ]);
  });

  it("lists the outliers with the parameters that make them so", () => {
    expect(modelOutliers(dist())).toEqual([{ id: "EMA-0007", params: ["D"] }]);
    const none = dist();
    none.units = none.units.map((u) => ({ ...u, outlier: false, outlier_parameters: [] }));
    expect(modelOutliers(none)).toEqual([]);
  });
});
