/** The fleet page's banner while a history load (the demo's seeding) is under way. */

import type { FleetSummary } from "../api/client";
import { formatCount } from "../lib/format";

export type Seeding = NonNullable<FleetSummary["seeding"]>;

/** How often the fleet page refreshes while the history is being seeded [ms]. */
export const SEEDING_REFRESH_MS = 2_000;

/** "Seeding history: 120 of 360 tests". */
export function seedingText(s: Seeding): string {
  return `Seeding history: ${formatCount(s.done)} of ${formatCount(s.total)} tests`;
}

/** The auto-refresh period: faster while seeding, unless refreshing is off or paused (undefined). */
export function fleetRefreshMs(period: number, paused: boolean, seeding: boolean): number | undefined {
  if (paused || !period) return undefined;
  return seeding ? Math.min(period, SEEDING_REFRESH_MS) : period;
}

export function SeedingBanner({ seeding }: { seeding: Seeding | null | undefined }) {
  if (!seeding) return null;
  return (
    <div class="callout callout-info seeding" role="status" data-testid="seeding">
      <strong>{seedingText(seeding)}</strong>
      <progress class="seeding-bar" max={seeding.total} value={seeding.done} aria-label="History seeded" />
      <span>The trends and statuses fill in as the tests are stored; the live tests follow.</span>
    </div>
  );
}
