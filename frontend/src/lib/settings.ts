/** User settings kept in localStorage: the live Rerun view's URL. */

const RERUN_KEY = "ema.rerunUrl";

/** The Rerun viewer URL: `?rerun=URL` in the page's address wins (and is remembered), then the
 * stored setting. A `{actuator_id}` in it is replaced by the actuator shown. */
export function initialRerunUrl(search: string, storage: Pick<Storage, "getItem" | "setItem"> | null): string {
  const fromUrl = new URLSearchParams(search).get("rerun");
  if (fromUrl !== null) {
    try {
      storage?.setItem(RERUN_KEY, fromUrl);
    } catch {
      /* ignore */
    }
    return fromUrl;
  }
  try {
    return storage?.getItem(RERUN_KEY) ?? "";
  } catch {
    return "";
  }
}

export function saveRerunUrl(url: string, storage: Pick<Storage, "setItem" | "removeItem"> | null): void {
  try {
    if (url) storage?.setItem(RERUN_KEY, url);
    else storage?.removeItem(RERUN_KEY);
  } catch {
    /* ignore */
  }
}

/** Auto-refresh period from `?refresh=SECONDS` (0 switches it off; at least 2 s), else the default. */
export function refreshPeriodMs(search: string, defaultMs: number): number {
  const raw = new URLSearchParams(search).get("refresh");
  if (raw === null || raw.trim() === "") return defaultMs;
  const s = Number(raw);
  if (!Number.isFinite(s) || s < 0) return defaultMs;
  return s === 0 ? 0 : Math.max(2, s) * 1000;
}

/** The link for one actuator, or null when none is configured or it is not an http(s) URL. */
export function rerunLink(template: string, actuatorId: string): string | null {
  const t = template.trim();
  if (!t) return null;
  const url = t.replace(/\{actuator_id\}/g, encodeURIComponent(actuatorId));
  try {
    const u = new URL(url, "http://placeholder.invalid");
    if (u.protocol !== "http:" && u.protocol !== "https:") return null;
  } catch {
    return null;
  }
  return url;
}
