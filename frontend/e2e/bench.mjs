// Performance figures of the dashboard in headless chromium against a real `ema serve`:
//
//   fleet page, 10,000 actuators: first meaningful paint (the table painted with its rows) < 1.5 s
//   fleet page: sort / filter / search / next page, click to the new rows painted     < 200 ms
//   actuator page, 1,000 tests per parameter: six trend plots rendered                  < 300 ms
//   production JavaScript bundle, gzipped                                               < 300 kB
//
// Run: npm run bench (after npm run build). Exits 1 if a figure misses its target.

import { readdirSync, readFileSync } from "node:fs";
import { join } from "node:path";
import { gzipSync } from "node:zlib";
import { FRONTEND, launchBrowser, removeDir, runPython, startServer, tempDir } from "./lib.mjs";

const RUNS = Number(process.env.BENCH_RUNS ?? 5);
const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];
const max = (xs) => Math.max(...xs);
const results = [];

function report(label, values, target, unit = "ms") {
  const m = median(values);
  const worst = max(values);
  const ok = worst < target;
  results.push(ok);
  const fmt = (v) => (unit === "ms" ? `${v.toFixed(0).padStart(5)} ms` : `${v.toFixed(1).padStart(5)} ${unit}`);
  console.log(`${ok ? "ok  " : "MISS"} ${label.padEnd(58)} median ${fmt(m)}   worst ${fmt(worst)}   (target < ${target} ${unit})`);
}

function bundle() {
  const dir = join(FRONTEND, "dist/assets");
  const files = readdirSync(dir);
  const size = (ext) =>
    files.filter((f) => f.endsWith(ext)).reduce((s, f) => {
      const b = readFileSync(join(dir, f));
      return { raw: s.raw + b.length, gz: s.gz + gzipSync(b, { level: 9 }).length };
    }, { raw: 0, gz: 0 });
  return { js: size(".js"), css: size(".css"), fonts: size(".woff2") };
}

/** Click (or type) in the page and time until the fleet table shows the new query, painted. */
async function timeFleetChange(page, action) {
  return page.evaluate(async (action) => {
    const table = () => document.querySelector("[data-testid=fleet-table]");
    const before = table()?.dataset.query;
    const t0 = performance.now();
    if (action.click) document.querySelector(action.click).click();
    if (action.search !== undefined) {
      const input = document.querySelector("[data-testid=search]");
      const setter = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
      setter.call(input, action.search);
      input.dispatchEvent(new Event("input", { bubbles: true }));
      input.dispatchEvent(new KeyboardEvent("keydown", { key: "Enter", bubbles: true }));
    }
    await new Promise((resolve, reject) => {
      const deadline = t0 + 10_000;
      const check = () => {
        const t = table();
        if (t && t.dataset.ready === "true" && t.dataset.query !== before) {
          requestAnimationFrame(() => setTimeout(resolve, 0));
        } else if (performance.now() > deadline) reject(new Error(`no new rows for ${JSON.stringify(action)}`));
        else requestAnimationFrame(check);
      };
      check();
    });
    return performance.now() - t0;
  }, action);
}

const tmp = tempDir("ema-bench-");
let server;
let browser;
try {
  const db = join(tmp, "scale.db");
  runPython("e2e/seed_scale.py", [db, "--actuators", "10000", "--tests", "1000"], "seeding 10,000 actuators");
  server = await startServer({ dbUrl: `sqlite:///${db}`, publicRead: true, dataDir: tmp });
  browser = await launchBrowser();
  const summary = await (await fetch(`${server.url}api/v1/fleet/summary?worst=0`)).json();
  console.log(`fleet: ${summary.count.toLocaleString("en")} actuators ${JSON.stringify(summary.by_status)}; ${RUNS} runs each\n`);

  // First meaningful paint: a fresh browser context per run (nothing cached).
  const fmp = [];
  const fcp = [];
  const lcp = [];
  for (let i = 0; i < RUNS + 1; i++) {
    const ctx = await browser.newContext({ viewport: { width: 1440, height: 900 } });
    const page = await ctx.newPage();
    await page.goto(server.url);
    await page.waitForFunction(() => performance.getEntriesByName("ema:fleet-painted").length > 0, null, { timeout: 15_000 });
    const m = await page.evaluate(
      () =>
        new Promise((resolve) => {
          const paint = performance.getEntriesByName("ema:fleet-painted")[0].startTime;
          const fcp = performance.getEntriesByName("first-contentful-paint")[0]?.startTime ?? NaN;
          new PerformanceObserver((list) => {
            const e = list.getEntries();
            resolve({ paint, fcp, lcp: e[e.length - 1]?.startTime ?? NaN });
          }).observe({ type: "largest-contentful-paint", buffered: true });
          setTimeout(() => resolve({ paint, fcp, lcp: NaN }), 1000);
        }),
    );
    if (i > 0) {
      // the first run warms the server (SQLite page cache, Python imports)
      fmp.push(m.paint);
      fcp.push(m.fcp);
      lcp.push(m.lcp);
    }
    await ctx.close();
  }
  report("fleet, 10,000 actuators: first meaningful paint (table)", fmp, 1500);
  report("fleet: first contentful paint", fcp, 1500);
  report("fleet: largest contentful paint", lcp.filter(Number.isFinite), 1500);

  // Sort, filter, search, page: each a server round trip and a re-render.
  const ctx = await browser.newContext({ viewport: { width: 1440, height: 900 } });
  const page = await ctx.newPage();
  await page.goto(`${server.url}?refresh=0`);
  await page.waitForSelector("[data-testid=fleet-table][data-ready=true]");
  const ops = {
    "sort by actuator id": [{ click: "[data-testid=sort-actuator_id]" }, { click: "[data-testid=sort-actuator_id]" }, { click: "[data-testid=sort-actuator_id]" }],
    "sort by worst change": [{ click: "[data-testid=sort-worst_change_pct]" }, { click: "[data-testid=sort-worst_change_pct]" }, { click: "[data-testid=sort-worst_change_pct]" }],
    "sort by last test": [{ click: "[data-testid=sort-last_test_at]" }, { click: "[data-testid=sort-last_test_at]" }, { click: "[data-testid=sort-last_test_at]" }],
    "filter by status (alarm, then off)": [{ click: "[data-testid=summary-alarm]" }, { click: "[data-testid=summary-alarm]" }],
    "filter by status (watch + no baseline, then off)": [{ click: "[data-testid=summary-watch]" }, { click: "[data-testid=summary-unknown]" }, { click: "[data-testid=summary-watch]" }, { click: "[data-testid=summary-unknown]" }],
    "search (Enter; typing waits 250 ms for the text to settle)": [{ search: "tail 12" }, { search: "EMA-099" }, { search: "" }],
    "next page": [{ click: "[data-testid=next]" }, { click: "[data-testid=next]" }, { click: "[data-testid=prev]" }, { click: "[data-testid=prev]" }],
  };
  for (const [label, steps] of Object.entries(ops)) {
    const times = [];
    for (let r = 0; r < RUNS; r++) for (const s of steps) times.push(await timeFleetChange(page, s));
    report(`fleet: ${label}`, times.slice(steps.length > 2 ? 0 : 1), 200);
  }
  await ctx.close();

  // The actuator page with 1,000 tests per parameter.
  const render = [];
  const total = [];
  for (let i = 0; i < RUNS + 1; i++) {
    const c = await browser.newContext({ viewport: { width: 1440, height: 900 } });
    const p = await c.newPage();
    await p.goto(`${server.url}?refresh=0#/`);
    await p.waitForSelector("[data-testid=fleet-table][data-ready=true]");
    await p.waitForLoadState("networkidle"); // the fleet page has settled, as before a person clicks
    const m = await p.evaluate(async () => {
      const t0 = performance.now();
      location.hash = "#/actuators/EMA-00000";
      await new Promise((resolve) => {
        const check = () => {
          const g = document.querySelector("[data-testid=trend-grid]");
          if (g?.dataset.drawn === "change") requestAnimationFrame(() => setTimeout(resolve, 0));
          else requestAnimationFrame(check);
        };
        check();
      });
      const g = document.querySelector("[data-testid=trend-grid]");
      const pts = [...g.querySelectorAll("figure")].map((f) => Number(f.dataset.points));
      return { total: performance.now() - t0, render: Number(g.dataset.renderMs), tests: Number(g.dataset.tests), pts };
    });
    if (i === 0) console.log(`actuator EMA-00000: ${m.tests} tests, points per parameter ${m.pts.join(", ")}`);
    else {
      render.push(m.render);
      total.push(m.total);
    }
    await c.close();
  }
  report("actuator, 1,000 tests x 6 parameters: plots rendered", render, 300);
  report("actuator: click to plots painted (fetch + render)", total, 300);

  const b = bundle();
  console.log("");
  report("production JavaScript bundle, gzipped", [b.js.gz / 1024], 300, "kB");
  console.log(
    `     (JavaScript ${(b.js.raw / 1024).toFixed(1)} kB raw; CSS ${(b.css.gz / 1024).toFixed(1)} kB gzipped; ` +
      `fonts ${(b.fonts.raw / 1024).toFixed(0)} kB in all subsets, the latin one loaded)`,
  );
} finally {
  await browser?.close();
  await server?.stop();
  removeDir(tmp);
}
const failed = results.filter((ok) => !ok).length;
console.log(`\n${results.length - failed} passed, ${failed} failed`);
process.exit(failed ? 1 : 0);
