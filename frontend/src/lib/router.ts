/** Hash routing (`#/actuators/EMA-0001?mode=absolute`): works from any static file server. */

export type Route =
  | { name: "fleet"; params: URLSearchParams }
  | { name: "actuator"; id: string; params: URLSearchParams }
  | { name: "alarms"; params: URLSearchParams }
  | { name: "not-found"; path: string; params: URLSearchParams };

export function parseHash(hash: string): Route {
  const raw = hash.replace(/^#/, "") || "/";
  const [path, query = ""] = raw.split("?", 2);
  const params = new URLSearchParams(query);
  const parts = path.split("/").filter(Boolean);
  if (parts.length === 0 || (parts.length === 1 && parts[0] === "fleet")) return { name: "fleet", params };
  if (parts[0] === "actuators" && parts.length === 2) return { name: "actuator", id: decodeURIComponent(parts[1]), params };
  if (parts[0] === "alarms" && parts.length === 1) return { name: "alarms", params };
  return { name: "not-found", path, params };
}

export function href(path: string, params?: URLSearchParams | Record<string, string>): string {
  const p = params instanceof URLSearchParams ? params : new URLSearchParams(params ?? {});
  const q = p.toString();
  return `#${path}${q ? `?${q}` : ""}`;
}

export function actuatorHref(id: string, params?: Record<string, string>): string {
  return href(`/actuators/${encodeURIComponent(id)}`, params);
}

/** Change the URL without adding a history entry (filters typed into a box). */
export function replaceHash(h: string): void {
  if (location.hash === h) return;
  history.replaceState(history.state, "", h);
  window.dispatchEvent(new HashChangeEvent("hashchange"));
}

/** Go to a route, as a new history entry. The route is told at once (a real `location.hash`
 * assignment would announce it a task later); back and forward fire `hashchange` as usual. */
export function navigate(h: string): void {
  if (location.hash === h) return;
  history.pushState(null, "", h);
  window.dispatchEvent(new HashChangeEvent("hashchange"));
}
