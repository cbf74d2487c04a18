/** The application shell: header with navigation and sign-in, the routed page, notifications. */

import "./styles/topbar.css";
import { useCallback, useEffect, useMemo, useState } from "preact/hooks";
import type { Api } from "./api/client";
import { KeyBadge, RerunDialog, SignInDialog } from "./components/dialogs";
import { Ctx, type AppContext } from "./context";
import type { KeyStore } from "./lib/auth";
import { useKey, useResource, useRoute } from "./lib/hooks";
import { saveRerunUrl } from "./lib/settings";
import { ActuatorPage } from "./pages/actuator/ActuatorPage";
import { AlarmsPage } from "./pages/Alarms";
import { FleetPage } from "./pages/Fleet";

export function App({
  api,
  keys,
  initialRerun,
  refreshMs,
}: {
  api: Api;
  keys: KeyStore;
  initialRerun: string;
  refreshMs: number;
}) {
  const route = useRoute();
  const key = useKey(keys);
  const [signIn, setSignIn] = useState<{ open: boolean; reason?: string }>({ open: false });
  const [rerunOpen, setRerunOpen] = useState(false);
  const [rerunUrl, setRerun] = useState(initialRerun);
  const [toast, setToast] = useState<{ id: number; text: string } | null>(null);

  const notify = useCallback((text: string) => setToast({ id: Date.now(), text }), []);
  const [version, setVersion] = useState(0);
  const changed = useCallback(() => setVersion((v) => v + 1), []);
  useEffect(() => {
    if (!toast) return undefined;
    const id = window.setTimeout(() => setToast(null), 5000);
    return () => window.clearTimeout(id);
  }, [toast]);

  const ctx: AppContext = useMemo(
    () => ({
      api,
      keys,
      signIn: (reason?: string) => setSignIn({ open: true, reason }),
      notify,
      changed,
      rerunUrl,
      refreshMs,
      setRerunUrl: (u: string) => {
        setRerun(u);
        saveRerunUrl(u, window.localStorage);
      },
    }),
    [api, keys, notify, changed, rerunUrl, refreshMs],
  );

  // The open-alarm count in the navigation, kept fresh.
  const summary = useResource(`nav:${key ?? ""}:${version}`, (s) => api.fleetSummary(s), { refreshMs: refreshMs ? Math.max(refreshMs, 30_000) : 0 });
  const openAlarms = summary.data
    ? (summary.data.open_alarms["active_unacknowledged"] ?? 0) + (summary.data.open_alarms["cleared_unacknowledged"] ?? 0)
    : 0;

  useEffect(() => {
    const base = "EMA fleet health";
    document.title =
      route.name === "actuator" ? `${route.id} · ${base}` : route.name === "alarms" ? `Alarms · ${base}` : base;
  }, [route]);

  const role = keys.role();
  return (
    <Ctx.Provider value={ctx}>
      <a class="skip-link" href="#main" onClick={(e) => { e.preventDefault(); document.getElementById("main")?.focus(); }}>
        Skip to content
      </a>
      <header class="topbar">
        <div class="topbar-inner">
          <a class="brand" href="#/">
            <svg class="brand-mark" viewBox="0 0 16 16" aria-hidden="true">
              <rect width="16" height="16" rx="4" />
              <path d="M3 10h3l2-5 2 7 1-2h2" />
            </svg>
            <span>
              EMA <span class="brand-light">fleet health</span>
            </span>
          </a>
          <nav class="nav" aria-label="Main">
            <a href="#/" aria-current={route.name === "fleet" || route.name === "actuator" ? "page" : undefined}>
              Fleet
            </a>
            <a href="#/alarms" aria-current={route.name === "alarms" ? "page" : undefined}>
              Alarms
              {openAlarms > 0 && (
                <span class="nav-count" aria-label={`${openAlarms} to acknowledge`}>
                  {openAlarms}
                </span>
              )}
            </a>
          </nav>
          <div class="auth" data-testid="auth">
            {key ? (
              <>
                <span class="auth-role auth-role-signed">
                  <span class="dot dot-on" aria-hidden="true" /> {role ?? "signed in"}
                </span>
                <KeyBadge keyValue={key} />
                <button type="button" class="btn btn-ghost btn-sm" onClick={() => { keys.set(null); notify("Signed out."); }}>
                  Sign out
                </button>
              </>
            ) : (
              <>
                <span class="auth-role muted" title="Reading without a key (the server allows public reads)">
                  <span class="dot" aria-hidden="true" /> Read-only
                </span>
                <button type="button" class="btn btn-sm" onClick={() => setSignIn({ open: true })}>
                  Sign in
                </button>
              </>
            )}
          </div>
        </div>
      </header>
      <main id="main" tabIndex={-1} class="page">
        {/* keyed by the key in use (signing in or out reloads what the page shows) and, for an
            actuator, by its id: nothing of one actuator is ever shown under another's name */}
        {route.name === "fleet" && <FleetPage key={`f:${key ?? ""}`} params={route.params} />}
        {route.name === "actuator" && (
          <ActuatorPage key={`a:${key ?? ""}:${route.id}`} id={route.id} params={route.params} onRerunSettings={() => setRerunOpen(true)} />
        )}
        {route.name === "alarms" && <AlarmsPage key={`l:${key ?? ""}`} params={route.params} />}
        {route.name === "not-found" && (
          <div class="empty">
            <h1 class="empty-title">No page at {route.path}</h1>
            <p>
              <a href="#/">Go to the fleet overview</a>
            </p>
          </div>
        )}
      </main>
      <footer class="footer">
        <span>EMA fleet health · condition monitoring from perturbation tests (SRIV model, six physical parameters)</span>
        <span>
          <a href="./docs" target="_blank" rel="noreferrer">
            REST API
          </a>{" "}
          ·{" "}
          <button type="button" class="linklike" onClick={() => setRerunOpen(true)}>
            Live view settings
          </button>
        </span>
      </footer>
      <div class="toast-region" role="status" aria-live="polite" data-testid="toast">
        {toast && (
          <div class="toast" key={toast.id}>
            {toast.text}
          </div>
        )}
      </div>
      <SignInDialog open={signIn.open} reason={signIn.reason} onClose={() => setSignIn({ open: false })} />
      <RerunDialog open={rerunOpen} onClose={() => setRerunOpen(false)} />
    </Ctx.Provider>
  );
}
