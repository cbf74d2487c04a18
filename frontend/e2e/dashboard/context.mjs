// What every part of the dashboard's end-to-end suite shares: the seeded server, the empty one,
// the browser, and the page helpers. Importing this module registers the suite's before/after
// hooks once (ES modules are evaluated once), so the servers start once for all the parts that
// e2e/dashboard.test.mjs imports. The bindings below are live: they hold the servers once
// `before` has run.

import assert from "node:assert/strict";
import { mkdirSync } from "node:fs";
import { join } from "node:path";
import { after, before } from "node:test";
import { launchBrowser, makeKey, readJson, removeDir, runPython, SCREENSHOTS, startServer, tempDir } from "../lib.mjs";

export const LABEL = { ok: "OK", watch: "Watch", alarm: "Alarm", unknown: "No baseline" };

export let tmp;
export let seed;
export let server;
export let empty;
export let emptyKey;
export let browser;

before(async () => {
  tmp = tempDir();
  const db = join(tmp, "ema.db");
  runPython("e2e/seed.py", [db, join(tmp, "seed.json")], "seeding the e2e database");
  seed = readJson(join(tmp, "seed.json"));
  const emptyUrl = `sqlite:///${join(tmp, "empty.db")}`;
  emptyKey = makeKey(emptyUrl, "viewer");
  [server, empty, browser] = await Promise.all([
    startServer({ dbUrl: `sqlite:///${db}`, publicRead: true, dataDir: tmp }),
    startServer({ dbUrl: emptyUrl, publicRead: false, dataDir: tmp }),
    launchBrowser(),
  ]);
  mkdirSync(SCREENSHOTS, { recursive: true });
});

after(async () => {
  await browser?.close();
  await Promise.all([server?.stop(), empty?.stop()]);
  removeDir(tmp);
});

/** A fresh page (own sessionStorage) that fails the test on any page error. */
export async function open(path = "", { width = 1440, height = 900, query = "" } = {}) {
  const context = await browser.newContext({ viewport: { width, height }, deviceScaleFactor: 1 });
  const page = await context.newPage();
  const errors = [];
  page.on("pageerror", (e) => errors.push(e.message));
  page.on("console", (m) => {
    if (m.type() === "error" && !/status of 40[13]/.test(m.text())) errors.push(m.text());
  });
  await page.goto(`${server.url}${query}#${path}`);
  page.assertNoErrors = () => assert.deepEqual(errors, [], "no errors in the page");
  return page;
}

export async function rows(page) {
  await page.waitForSelector("[data-testid=fleet-table][data-ready=true]");
  return page.$$eval("[data-testid=fleet-row]", (trs) =>
    trs.map((tr) => ({
      id: tr.dataset.actuator,
      status: tr.dataset.status,
      label: tr.querySelector(".badge")?.textContent?.replace(/[●◆▲○]/g, "").trim(),
    })),
  );
}

/** Wait until the fleet table shows the result of a query that satisfies `pred`. */
export async function waitRows(page, pred, what) {
  const deadline = Date.now() + 10_000;
  for (;;) {
    const r = await rows(page);
    if (pred(r)) return r;
    if (Date.now() > deadline) assert.fail(`${what}: got ${JSON.stringify(r)}`);
    await page.waitForTimeout(50);
  }
}

export async function signIn(page, key) {
  await page.getByRole("button", { name: "Sign in" }).first().click();
  await page.locator("dialog[open] input[name=api-key]").fill(key);
  await page.locator("dialog[open] button[type=submit]").click();
}

/** Boxes that scroll sideways inside the page (a table too wide for a phone, in its own scroller). */
export function sidewaysScrollers(page) {
  return page.evaluate(() => {
    const out = [];
    for (const el of document.querySelectorAll("body *")) {
      const ox = getComputedStyle(el).overflowX;
      if ((ox === "auto" || ox === "scroll") && el.scrollWidth > el.clientWidth + 1) {
        out.push(`${el.tagName.toLowerCase()}.${[...el.classList].join(".")} (${el.scrollWidth} in ${el.clientWidth} px)`);
      }
    }
    return out;
  });
}
