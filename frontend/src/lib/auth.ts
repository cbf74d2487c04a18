/** The API key for actions, kept for the browser session (sessionStorage), and its role as the
 * server told it (`GET /api/v1/auth/whoami` at sign-in): no table of key prefixes here. */

import type { Roles } from "../api/client";

export type Role = "viewer" | "maintainer" | "gateway" | "admin";

const STORAGE_KEY = "ema.apiKey";
const ROLE_KEY = "ema.apiKeyRole";
const ROLES: readonly string[] = ["viewer", "maintainer", "gateway", "admin"];

/** A role the server named (`whoami`'s `role`), or null for anything else (`public`, unknown). */
export function asRole(role: string | null | undefined): Role | null {
  return role && ROLES.includes(role) ? (role as Role) : null;
}

/** Whether a role may perform an action, by the server's table (`GET /api/v1/roles`); false
 * while the table is not loaded (the server decides in any case: this only guides the UI). */
export function roleMay(roles: Roles | undefined, role: Role | null, action: string): boolean {
  if (role === null || !roles) return false;
  return roles.data.some((r) => r.role === role && r.may.includes(action));
}

/** Whether to offer an action to a key: by the server's table once it is read; not while it is
 * loading; when it could not be read (`tableFailed`), to any signed-in key, since the server
 * decides and explains a refusal (a failed read of the table must not disable the button for good). */
export function offerAction(roles: Roles | undefined, tableFailed: boolean, role: Role | null, action: string): boolean {
  if (role === null) return false;
  if (!roles) return tableFailed;
  return roleMay(roles, role, action);
}

type Listener = (key: string | null) => void;

export class KeyStore {
  private listeners = new Set<Listener>();
  private key: string | null;
  private keyRole: Role | null;

  constructor(private storage: Pick<Storage, "getItem" | "setItem" | "removeItem"> | null) {
    let k: string | null = null;
    let r: string | null = null;
    try {
      k = storage?.getItem(STORAGE_KEY) ?? null;
      r = storage?.getItem(ROLE_KEY) ?? null;
    } catch {
      k = null;
    }
    this.key = k;
    this.keyRole = k ? asRole(r) : null;
  }

  get(): string | null {
    return this.key;
  }

  /** The key's role as the server told it when the key was set (null: no key, or not told). */
  role(): Role | null {
    return this.key ? this.keyRole : null;
  }

  /** Keep `key` (null: sign out) with the role the server gave it (`api.whoami(key).role`). */
  set(key: string | null, role?: string | null): void {
    this.key = key && key.trim() ? key.trim() : null;
    this.keyRole = this.key ? asRole(role) : null;
    try {
      if (this.key) {
        this.storage?.setItem(STORAGE_KEY, this.key);
        if (this.keyRole) this.storage?.setItem(ROLE_KEY, this.keyRole);
        else this.storage?.removeItem(ROLE_KEY);
      } else {
        this.storage?.removeItem(STORAGE_KEY);
        this.storage?.removeItem(ROLE_KEY);
      }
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
