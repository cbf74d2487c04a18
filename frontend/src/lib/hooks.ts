/** Small hooks: data loading with auto-refresh, the route, the signed-in key. */

import { useCallback, useEffect, useLayoutEffect, useRef, useState } from "preact/hooks";
import { asApiError, type ApiError } from "../api/client";
import { parseHash, type Route } from "./router";
import type { KeyStore } from "./auth";

export interface Resource<T> {
  data: T | undefined;
  error: ApiError | undefined;
  /** A load for a new key is in flight (the previous data may still be shown). */
  loading: boolean;
  /** When the data shown was fetched (ms since epoch). */
  updatedAt: number | undefined;
  /** The key the data shown belongs to. */
  dataKey: string | undefined;
  reload: () => void;
}

export interface ResourceOptions {
  /** Re-fetch every so often while the page is visible (silently: no loading state). */
  refreshMs?: number;
  /** Skip fetching (e.g. no id yet). */
  enabled?: boolean;
}

/** Load `fetcher()` whenever `key` changes; a newer load cancels an older one. */
export function useResource<T>(
  key: string,
  fetcher: (signal: AbortSignal) => Promise<T>,
  opts: ResourceOptions = {},
): Resource<T> {
  const { refreshMs, enabled = true } = opts;
  const [state, setState] = useState<Omit<Resource<T>, "reload">>({
    data: undefined,
    error: undefined,
    loading: enabled,
    updatedAt: undefined,
    dataKey: undefined,
  });
  const fetcherRef = useRef(fetcher);
  fetcherRef.current = fetcher;
  const ctrl = useRef<AbortController | null>(null);
  const [tick, setTick] = useState(0);

  const run = useCallback(
    (silent: boolean) => {
      ctrl.current?.abort();
      const c = new AbortController();
      ctrl.current = c;
      if (!silent) setState((s) => ({ ...s, loading: true }));
      fetcherRef.current(c.signal).then(
        (data) => {
          if (c.signal.aborted) return;
          setState({ data, error: undefined, loading: false, updatedAt: Date.now(), dataKey: key });
        },
        (e: unknown) => {
          if (c.signal.aborted) return;
          const error = asApiError(e);
          // A failed silent refresh keeps the data on screen and says so; a failed load of
          // another key drops the data of the old one (it would be shown under the new name).
          setState((s) => (s.dataKey === key ? { ...s, error, loading: false } : { ...s, data: undefined, dataKey: undefined, updatedAt: undefined, error, loading: false }));
        },
      );
    },
    [key],
  );

  // A layout effect: the request leaves right after the render, not a frame later.
  useLayoutEffect(() => {
    if (!enabled) return undefined;
    run(false);
    return () => ctrl.current?.abort();
  }, [key, enabled, tick, run]);

  useEffect(() => {
    if (!enabled || !refreshMs) return undefined;
    const id = window.setInterval(() => {
      if (!document.hidden) run(true);
    }, refreshMs);
    return () => window.clearInterval(id);
  }, [refreshMs, enabled, run]);

  const reload = useCallback(() => setTick((t) => t + 1), []);
  return { ...state, reload };
}

export function useRoute(): Route {
  const [route, setRoute] = useState(() => parseHash(location.hash));
  useEffect(() => {
    const on = () => setRoute(parseHash(location.hash));
    window.addEventListener("hashchange", on);
    return () => window.removeEventListener("hashchange", on);
  }, []);
  return route;
}

export function useKey(store: KeyStore): string | null {
  const [key, setKey] = useState(store.get());
  useEffect(() => store.subscribe(setKey), [store]);
  return key;
}

/** A value that updates every `ms` (for "updated 12 s ago"). */
export function useNow(ms = 10_000): number {
  const [now, setNow] = useState(Date.now());
  useEffect(() => {
    const id = window.setInterval(() => setNow(Date.now()), ms);
    return () => window.clearInterval(id);
  }, [ms]);
  return now;
}

/** `value`, settled for `ms` (search as you type without a request per keystroke). */
export function useDebounced<T>(value: T, ms: number): T {
  const [v, setV] = useState(value);
  useEffect(() => {
    const id = window.setTimeout(() => setV(value), ms);
    return () => window.clearTimeout(id);
  }, [value, ms]);
  return v;
}
