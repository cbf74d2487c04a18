/** The API key for actions, kept for the browser session (sessionStorage), and its role. */

export type Role = "viewer" | "maintainer" | "gateway" | "admin";

const STORAGE_KEY = "ema.apiKey";
const PREFIX: Record<string, Role> = { vi: "viewer", ma: "maintainer", ga: "gateway", ad: "admin" };

/** What each role may do in the dashboard (the server decides; this only guides the UI). */
const MAY: Record<Role, ReadonlySet<string>> = {
  viewer: new Set(),
  gateway: new Set(),
  maintainer: new Set(["ack_alarm", "rebaseline", "request_test"]),
  admin: new Set(["ack_alarm", "rebaseline", "request_test"]),
};

/** The role a key was made for, from its prefix (`ema_ma_…` is a maintainer key). */
export function roleOfKey(key: string): Role | null {
  const m = /^ema_([a-z]{2})_/.exec(key.trim());
  return (m && PREFIX[m[1]]) || null;
}

export function roleMay(role: Role | null, action: string): boolean {
  return role !== null && MAY[role].has(action);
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
