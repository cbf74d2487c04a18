import { createContext } from "preact";
import { useContext } from "preact/hooks";
import type { Api } from "./api/client";
import type { KeyStore } from "./lib/auth";

export interface AppContext {
  api: Api;
  keys: KeyStore;
  /** Open the sign-in dialog (with an optional reason shown at its top). */
  signIn: (reason?: string) => void;
  /** Announce something to screen readers and show it briefly. */
  notify: (message: string) => void;
  /** Something was changed through the API (an acknowledgement, a re-baseline): refresh the counts. */
  changed: () => void;
  rerunUrl: string;
  /** How often the lists refresh themselves [ms] (0: never); `?refresh=SECONDS` sets it. */
  refreshMs: number;
  setRerunUrl: (url: string) => void;
}

export const Ctx = createContext<AppContext | null>(null);

export function useApp(): AppContext {
  const c = useContext(Ctx);
  if (!c) throw new Error("useApp outside the app");
  return c;
}
