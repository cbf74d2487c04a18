/** The six physical parameters of the common model, with the units the dashboard shows them in. */

export const PARAMS = ["R", "L", "D", "J", "Kt", "Ke"] as const;
export type Param = (typeof PARAMS)[number];

export interface ParamInfo {
  symbol: Param;
  /** Plain-language name. */
  name: string;
  /** SI unit of the API's values. */
  unit: string;
  /** Display unit: value_in_display = value_SI * scale. */
  displayUnit: string;
  scale: number;
  /** Fault family a change of this parameter points to. */
  family: string;
}

export const PARAM_INFO: Record<Param, ParamInfo> = {
  R: { symbol: "R", name: "winding resistance", unit: "Ω", displayUnit: "Ω", scale: 1, family: "winding" },
  L: { symbol: "L", name: "winding inductance", unit: "H", displayUnit: "mH", scale: 1e3, family: "winding" },
  D: {
    symbol: "D",
    name: "viscous friction",
    unit: "N·m·s/rad",
    displayUnit: "×10⁻⁴ N·m·s/rad",
    scale: 1e4,
    family: "friction",
  },
  J: { symbol: "J", name: "inertia", unit: "kg·m²", displayUnit: "×10⁻⁴ kg·m²", scale: 1e4, family: "inertia" },
  Kt: { symbol: "Kt", name: "torque constant", unit: "N·m/A", displayUnit: "N·m/A", scale: 1, family: "magnet" },
  Ke: { symbol: "Ke", name: "back-emf constant", unit: "V·s/rad", displayUnit: "V·s/rad", scale: 1, family: "magnet" },
};

export function isParam(s: string): s is Param {
  return (PARAMS as readonly string[]).includes(s);
}
