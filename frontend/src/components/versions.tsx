/** The trend's mark when it mixes results of two versions of the analysis method. */

import type { Trend } from "../lib/trend";
import { formatCount } from "../lib/format";

/** The versions of the trend's points, oldest version first, with their counts. */
export function trendVersions(t: Trend): { version: string; count: number }[] {
  const counts = t.analysis_versions ?? {};
  return Object.entries(counts)
    .map(([version, count]) => ({ version, count }))
    .sort((a, b) => a.version.localeCompare(b.version, undefined, { numeric: true }));
}

/** "This trend mixes analysis versions 1 (5 tests) and 2 (3 tests)", or null when it does not. */
export function mixedVersionsText(t: Trend): string | null {
  const v = trendVersions(t);
  if (v.length < 2) return null;
  const parts = v.map((x) => `${x.version} (${formatCount(x.count)} test${x.count === 1 ? "" : "s"})`);
  return `This trend mixes analysis versions ${parts.slice(0, -1).join(", ")} and ${parts[parts.length - 1]}`;
}

export function VersionNotice({ trend }: { trend: Trend }) {
  const text = mixedVersionsText(trend);
  if (!text) return null;
  return (
    <p class="callout callout-warn" role="status" data-testid="mixed-versions">
      <strong>{text}.</strong> Points of different methods are not comparable: re-analyse the history
      (<code>ema reanalyze --actuator {trend.actuator_id}</code>, then <code>--confirm</code>), or read one version
      with <code>?analysis_version=</code>.
    </p>
  );
}
