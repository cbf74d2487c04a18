/** The API key for actions, kept for the browser session (sessionStorage), and its role. */

import type { Roles } from "../api/client";

export type Role = "viewer" | "maintainer" | "gateway" | "admin";

const STORAGE_KEY = "ema.apiKey";
const PREFIX: Record<string, Role> = { vi: "viewer", ma: "maintainer", ga: "gateway", ad: "admin" };

/** The role a key was made for, from its prefix (`ema_ma_…` is a maintainer key). */
export function roleOfKey(key: string): Role | null {
  const m = /^ema_([a-z]{2})_/.exec(key.trim());
  return (m && PREFIX[m[1]]) || null;
}

/** Whether a role may perform an action, by the server's table (`GET /api/v1/roles`); false
 * while the table is not loaded (the server decides in any case: this only guides the UI). */
export function roleMay(roles: Roles | undefined, role: Role | null, action: string): boolean {
  if (role === null || !roles) return false;
  return roles.data.some((r) => r.role === role && r.may.includes(action));
}

type Listener = (key: string | null) => void;

export class KeyStore {
  private listeners = new Set<Listener>();
  private key: string | null;

  constructor(private storage: Pick<Storage, "getItem" | "setItem" | "removeItem"> | null) {
    let k: string | null = null;
    try {
      k = storage?.getItem(STORAGE_KEY) ?? null;
    } catch {
      k = null;
    }
    this.key = k;
  }

  get(): string | null {
    return this.key;
  }

  role(): Role | null {
    return this.key ? roleOfKey(this.key) : null;
  }

  set(key: string | null): void {
    this.key = key && key.trim() ? key.trim() : null;
    try {
      if (this.key) this.storage?.setItem(STORAGE_KEY, this.key);
      else this.storage?.removeItem(STORAGE_KEY);
    } catch {
      /* storage may be unavailable (private mode): the key lives in memory then */
    }
    for (const l of this.listeners) l(this.key);
  }

  subscribe(l: Listener): () => void {
    this.listeners.add(l);
    return () => this.listeners.delete(l);
  }
}
