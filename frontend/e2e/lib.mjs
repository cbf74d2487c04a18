// Shared by the end-to-end suite and the bench: a seeded database, a real `ema serve` on a free
// loopback port, and Debian's chromium driven by playwright-core.

import { spawn, spawnSync } from "node:child_process";
import { existsSync, mkdtempSync, readFileSync, rmSync } from "node:fs";
import { createServer } from "node:net";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

export const FRONTEND = resolve(dirname(fileURLToPath(import.meta.url)), "..");
export const ROOT = resolve(FRONTEND, "..");
export const PYTHON = process.env.EMA_PYTHON ?? join(ROOT, ".venv/bin/python");
export const EMA = process.env.EMA_BIN ?? join(ROOT, ".venv/bin/ema");
export const CHROMIUM = process.env.CHROMIUM ?? "/usr/bin/chromium";
// Screenshots go to a scratch folder so that a test run leaves the tree clean; `make screenshots`
// sets EMA_SCREENSHOTS=docs/screenshots to refresh the ones the docs show.
export const SCREENSHOTS = process.env.EMA_SCREENSHOTS
  ? join(ROOT, process.env.EMA_SCREENSHOTS)
  : join(tmpdir(), "ema-e2e-screenshots");

export function tempDir(prefix = "ema-e2e-") {
  return mkdtempSync(join(tmpdir(), prefix));
}

export function removeDir(dir) {
  if (dir) rmSync(dir, { recursive: true, force: true });
}

/** Run a Python script of the repository (seeding); its stderr is passed through. */
export function runPython(script, args, label) {
  const t0 = Date.now();
  const r = spawnSync(PYTHON, [join(FRONTEND, script), ...args], { cwd: ROOT, stdio: ["ignore", "inherit", "inherit"] });
  if (r.status !== 0) throw new Error(`${label ?? script} failed (exit ${r.status})`);
  return Date.now() - t0;
}

/** Make an API key on a database with the CLI (prints the key). */
export function makeKey(dbUrl, role) {
  const r = spawnSync(EMA, ["keys", "create", "--role", role, "--db", dbUrl], { cwd: ROOT, encoding: "utf8" });
  if (r.status !== 0) throw new Error(`ema keys create failed: ${r.stderr}`);
  const key = r.stdout.split(/\s+/).find((w) => /^ema_[a-z]{2}_/.test(w));
  if (!key) throw new Error(`no key in the output of ema keys create: ${r.stdout}`);
  return key;
}

export function freePort() {
  return new Promise((res, rej) => {
    const s = createServer();
    s.unref();
    s.on("error", rej);
    s.listen(0, "127.0.0.1", () => {
      const { port } = s.address();
      s.close(() => res(port));
    });
  });
}

/** `ema serve` on a free loopback port; resolves when /healthz answers. */
export async function startServer({ dbUrl, publicRead = true, dataDir }) {
  if (!existsSync(join(FRONTEND, "dist/index.html"))) {
    throw new Error("frontend/dist is missing: run `npm run build` in frontend/ first");
  }
  const port = await freePort();
  const args = ["serve", "--host", "127.0.0.1", "--port", String(port), "--log-level", "warning"];
  if (publicRead) args.push("--public-read");
  const env = { ...process.env, EMA_DATABASE_URL: dbUrl, EMA_ANALYSIS_WORKERS: "0", EMA_PUBLIC_READ: publicRead ? "1" : "0" };
  if (dataDir) env.EMA_DATA_DIR = dataDir;
  const child = spawn(EMA, args, { cwd: ROOT, env, stdio: ["ignore", "ignore", "pipe"] });
  let log = "";
  child.stderr.on("data", (d) => {
    log += d.toString();
  });
  const url = `http://127.0.0.1:${port}/`;
  // A guard against a server that never starts, generous because a loaded 2-core machine can take
  // a minute to import the backend; not a timing assertion.
  const deadline = Date.now() + 180_000;
  for (;;) {
    if (child.exitCode !== null) throw new Error(`ema serve exited (${child.exitCode}):\n${log}`);
    try {
      const r = await fetch(`${url}healthz`);
      if (r.ok) break;
    } catch {
      /* not yet */
    }
    if (Date.now() > deadline) {
      child.kill("SIGKILL");
      throw new Error(`ema serve did not answer within 180 s:\n${log}`);
    }
    await new Promise((r) => setTimeout(r, 150));
  }
  return {
    url,
    port,
    log: () => log,
    async stop() {
      if (child.exitCode !== null) return;
      const done = new Promise((r) => child.once("exit", r));
      child.kill("SIGINT");
      const t = setTimeout(() => child.kill("SIGKILL"), 10_000);
      await done;
      clearTimeout(t);
    },
  };
}

export async function launchBrowser() {
  if (!existsSync(CHROMIUM)) {
    throw new Error(`${CHROMIUM} is missing: apt-get install -y chromium (or set CHROMIUM=/path/to/chromium)`);
  }
  return chromium.launch({
    executablePath: CHROMIUM,
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-dev-shm-usage"],
  });
}

export function readJson(path) {
  return JSON.parse(readFileSync(path, "utf8"));
}

/** GET an API path as JSON (optionally with a key). */
export async function apiGet(base, path, key) {
  const r = await fetch(new URL(path, base), { headers: key ? { Authorization: `Bearer ${key}` } : {} });
  if (!r.ok) throw new Error(`GET ${path}: ${r.status} ${await r.text()}`);
  return r.json();
}

/** The live view as `ema gateway --rerun serve` starts it (`live_view.view.RerunView`, a Rerun
 * server behind `live_view.offline`), with one actuator's tab; resolves with the viewer's URL. */
export async function startViewer() {
  const code = [
    "import sys",
    "from live_view.view import RerunView",
    "v = RerunView('serve', ['EMA-0001'])",
    "v.event('EMA-0001', 0.0, 'e2e: the live view is up')",
    "v.flush()",
    "print(v.url, flush=True)",
    "sys.stdin.read()",
    "v.close()",
  ].join("\n");
  const child = spawn(PYTHON, ["-c", code], { cwd: ROOT, env: { ...process.env, RERUN_ANALYTICS: "0" }, stdio: ["pipe", "pipe", "pipe"] });
  let err = "";
  child.stderr.on("data", (d) => {
    err += d.toString();
  });
  const url = await new Promise((res, rej) => {
    let out = "";
    const t = setTimeout(() => rej(new Error(`the live view did not start within 120 s:\n${err}`)), 120_000);
    child.stdout.on("data", (d) => {
      out += d.toString();
      const m = /^(http\S+)$/m.exec(out);
      if (m) {
        clearTimeout(t);
        res(m[1]);
      }
    });
    child.once("exit", (c) => {
      clearTimeout(t);
      rej(new Error(`the live view exited (${c}):\n${err}`));
    });
  });
  return {
    url,
    async stop() {
      if (child.exitCode !== null) return;
      const done = new Promise((r) => child.once("exit", r));
      child.stdin.end();
      const t = setTimeout(() => child.kill("SIGKILL"), 10_000);
      await done;
      clearTimeout(t);
    },
  };
}
