import { describe, expect, it } from "vitest";
import { COLORS } from "../src/components/plotStyle";

/** A CSS colour (#rrggbb or rgba()) as seen over an opaque background: [r, g, b] 0-255. */
function over(color: string, bg: [number, number, number]): [number, number, number] {
  const hex = /^#([0-9a-f]{2})([0-9a-f]{2})([0-9a-f]{2})$/i.exec(color);
  if (hex) return [1, 2, 3].map((k) => parseInt(hex[k], 16)) as [number, number, number];
  const m = /^rgba?\(\s*([\d.]+),\s*([\d.]+),\s*([\d.]+)(?:,\s*([\d.]+))?\s*\)$/.exec(color);
  if (!m) throw new Error(`not a colour: ${color}`);
  const a = m[4] === undefined ? 1 : Number(m[4]);
  return [0, 1, 2].map((k) => a * Number(m[k + 1]) + (1 - a) * bg[k]) as [number, number, number];
}

/** WCAG 2 contrast ratio of two opaque colours. */
function contrast(a: [number, number, number], b: [number, number, number]): number {
  const lum = (c: [number, number, number]) => {
    const [r, g, b] = c.map((v) => {
      const s = v / 255;
      return s <= 0.04045 ? s / 12.92 : ((s + 0.055) / 1.055) ** 2.4;
    });
    return 0.2126 * r + 0.7152 * g + 0.0722 * b;
  };
  const [hi, lo] = [lum(a), lum(b)].sort((x, y) => y - x);
  return (hi + 0.05) / (lo + 0.05);
}

describe("the plots' colours", () => {
  const white: [number, number, number] = [255, 255, 255]; // the plot box (--surface)
  // The axes' tick labels are 11 px text drawn on a canvas, which axe-core cannot see: WCAG AA
  // asks 4.5:1 of them. The temperature's line may stay faint; its axis labels may not.
  it.each([
    ["time and value axes", COLORS.axis],
    ["temperature axis", COLORS.temperatureAxis],
  ])("%s: labels at 4.5:1 or more on the plot's white", (_what, color) => {
    expect(contrast(over(color, white), white)).toBeGreaterThanOrEqual(4.5);
  });
  it("the oracle: #64748b on white is 4.76:1, the faint temperature 2.4:1", () => {
    expect(contrast(over("#64748b", white), white)).toBeCloseTo(4.76, 2);
    expect(contrast(over("rgba(194, 65, 12, 0.55)", white), white)).toBeCloseTo(2.4, 1);
  });
});
