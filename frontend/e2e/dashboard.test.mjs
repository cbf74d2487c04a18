// End-to-end tests of the dashboard in headless chromium against a real `ema serve`.
//
// The suite seeds its own SQLite database through the real pipeline (e2e/seed.py: simulated
// perturbation tests uploaded over the API), serves it on a free loopback port with public reads,
// and drives the built dashboard (frontend/dist). A second, empty server without public reads
// covers the first-run and sign-in states. Screenshots of every page go to docs/screenshots/.

import assert from "node:assert/strict";
import { mkdirSync, readFileSync } from "node:fs";
import { createRequire } from "node:module";
import { join } from "node:path";
import { after, before, describe, it } from "node:test";
import { apiGet, launchBrowser, makeKey, readJson, removeDir, runPython, SCREENSHOTS, startServer, startViewer, tempDir } from "./lib.mjs";

const AXE_SOURCE = readFileSync(createRequire(import.meta.url).resolve("axe-core"), "utf8");
const LABEL = { ok: "OK", watch: "Watch", alarm: "Alarm", unknown: "No baseline" };
const POINT = [43, 89, 195]; // the trend points' colour (#2b59c3)

let tmp;
let seed;
let server;
let empty;
let emptyKey;
let browser;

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
async function open(path = "", { width = 1440, height = 900, query = "" } = {}) {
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

async function rows(page) {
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
async function waitRows(page, pred, what) {
  const deadline = Date.now() + 10_000;
  for (;;) {
    const r = await rows(page);
    if (pred(r)) return r;
    if (Date.now() > deadline) assert.fail(`${what}: got ${JSON.stringify(r)}`);
    await page.waitForTimeout(50);
  }
}

async function signIn(page, key) {
  await page.getByRole("button", { name: "Sign in" }).first().click();
  await page.locator("dialog[open] input[name=api-key]").fill(key);
  await page.locator("dialog[open] button[type=submit]").click();
}

describe("fleet overview", () => {
  it("lists every actuator with its status in colour and in words", async () => {
    const page = await open("/");
    const got = await rows(page);
    assert.equal(got.length, Object.keys(seed.status).length);
    for (const r of got) {
      assert.equal(r.status, seed.status[r.id], `${r.id} status`);
      assert.equal(r.label, LABEL[r.status], `${r.id} says its status in words`);
    }
    // health order: alarms first, then watch, then no baseline, then ok
    const rank = { alarm: 0, watch: 1, unknown: 2, ok: 3 };
    const ranks = got.map((r) => rank[r.status]);
    assert.deepEqual(ranks, [...ranks].sort((a, b) => a - b));
    assert.deepEqual(got.slice(0, 3).map((r) => r.id), ["EMA-0002", "EMA-0003", "EMA-0004"]);
    // the summary bar counts by status
    for (const s of ["ok", "watch", "alarm", "unknown"]) {
      const n = Object.values(seed.status).filter((x) => x === s).length;
      const text = await page.textContent(`[data-testid=summary-${s}] .summary-count`);
      assert.equal(text.trim(), String(n), `summary count of ${s}`);
    }
    // worst change, blame and time-to-alarm of the actuators that have them
    const alarmRow = page.locator("[data-actuator=EMA-0002]");
    assert.match(await alarmRow.textContent(), /\+(29|30|31)\.\d\s%D/);
    assert.match(await alarmRow.textContent(), /friction rising/);
    assert.match(await page.locator("[data-actuator=EMA-0003]").textContent(), /winding degrading/);
    await page.screenshot({ path: join(SCREENSHOTS, "fleet.png") });
    page.assertNoErrors();
    await page.context().close();
  });

  it("searches by id and name, filters by status, sorts, and keeps it in the URL", async () => {
    const page = await open("/");
    await rows(page);
    await page.fill("[data-testid=search]", "tail 17");
    let got = await waitRows(page, (r) => r.length === 2, "search 'tail 17'");
    assert.deepEqual(got.map((r) => r.id).sort(), ["EMA-0003", "EMA-0004"]);
    assert.match(await page.evaluate(() => location.hash), /q=tail\+17/);
    await page.fill("[data-testid=search]", "ema-0005");
    got = await waitRows(page, (r) => r.length === 1, "search by id, any case");
    assert.equal(got[0].id, "EMA-0005");
    await page.fill("[data-testid=search]", "no such actuator");
    await page.waitForSelector("[data-testid=empty]");
    assert.match(await page.textContent("[data-testid=empty]"), /No actuator matches/);
    await page.fill("[data-testid=search]", "");
    await waitRows(page, (r) => r.length === 6, "search cleared");

    await page.click("[data-testid=summary-alarm]");
    got = await waitRows(page, (r) => r.length === 1, "filter alarm");
    assert.deepEqual(got.map((r) => r.status), ["alarm"]);
    assert.equal(await page.getAttribute("[data-testid=summary-alarm]", "aria-pressed"), "true");
    await page.click("[data-testid=summary-ok]");
    got = await waitRows(page, (r) => r.length === 4, "filter alarm + ok");
    assert.ok(got.every((r) => r.status === "alarm" || r.status === "ok"));
    assert.match(await page.evaluate(() => location.hash), /status=alarm%2Cok/);
    // the place survives a reload (state in the URL)
    await page.reload();
    got = await waitRows(page, (r) => r.length === 4, "filter after reload");
    await page.click("[data-testid=summary-alarm]");
    await page.click("[data-testid=summary-ok]");
    await waitRows(page, (r) => r.length === 6, "filters off");

    await page.click("[data-testid=sort-actuator_id]");
    got = await waitRows(page, (r) => r[0].id === "EMA-0001", "sort by id");
    assert.deepEqual(got.map((r) => r.id), ["EMA-0001", "EMA-0002", "EMA-0003", "EMA-0004", "EMA-0005", "EMA-0006"]);
    assert.equal(await page.getAttribute("th:has([data-testid=sort-actuator_id])", "aria-sort"), "ascending");
    await page.click("[data-testid=sort-actuator_id]");
    got = await waitRows(page, (r) => r[0].id === "EMA-0006", "sort by id, descending");
    await page.click("[data-testid=sort-actuator_id]");
    await waitRows(page, (r) => r[0].id === "EMA-0002", "back to health order");
    page.assertNoErrors();
    await page.context().close();
  });

  it("refreshes itself without losing the user's place", async () => {
    const page = await open("/?status=ok", { query: "?refresh=2" });
    await waitRows(page, (r) => r.length === 3, "ok filter");
    await page.focus("[data-testid=sort-last_test_at]");
    const first = Number(await page.getAttribute("[data-testid=refresh]", "data-updated"));
    await page.waitForFunction(
      (t) => Number(document.querySelector("[data-testid=refresh]")?.getAttribute("data-updated")) > t,
      first,
      { timeout: 10_000 },
    );
    const got = await rows(page);
    assert.equal(got.length, 3, "still filtered");
    assert.equal(await page.evaluate(() => document.activeElement?.getAttribute("data-testid")), "sort-last_test_at");
    page.assertNoErrors();
    await page.context().close();
  });

  it("is a list of cards on a phone, sorted from a menu", async () => {
    const page = await open("/", { width: 390, height: 844 });
    const got = await rows(page);
    assert.equal(got.length, Object.keys(seed.status).length);
    const cards = await page.$$eval("[data-testid=fleet-row]", (trs) =>
      trs.map((tr) => {
        const r = tr.getBoundingClientRect();
        return { left: r.left, right: r.right, display: getComputedStyle(tr).display, labels: [...tr.querySelectorAll("td[data-label]")].map((td) => td.dataset.label) };
      }),
    );
    for (const c of cards) {
      assert.equal(c.display, "grid", "each actuator is a card");
      assert.ok(c.left >= 0 && c.right <= 390, `a card fits the screen (${c.left}-${c.right})`);
      assert.deepEqual(c.labels, ["Worst change", "To blame", "Last test", "Open alarms", "Time to alarm"]);
    }
    assert.equal(await page.isVisible("[data-testid=sort-actuator_id]"), false, "no column headers");
    assert.deepEqual(await sidewaysScrollers(page), []);
    await page.selectOption("[data-testid=sort-select]", "actuator_id");
    await waitRows(page, (r) => r[0].id === "EMA-0001" && r[5].id === "EMA-0006", "sorted by id from the menu");
    assert.match(await page.evaluate(() => location.hash), /sort=actuator_id/);
    page.assertNoErrors();
    await page.context().close();
  });

  it("reads at a tablet's width", async () => {
    const page = await open("/", { width: 820, height: 1180 });
    await rows(page);
    const overflow = await page.evaluate(() => document.documentElement.scrollWidth - document.documentElement.clientWidth);
    assert.ok(overflow <= 0, `no sideways scrolling of the page (${overflow} px)`);
    await page.screenshot({ path: join(SCREENSHOTS, "fleet-tablet.png") });
    await page.context().close();
  });
});

/** Pixels of the points' colour on each trend canvas (a blank canvas has none). */
async function canvasInk(page) {
  return page.$$eval(
    "[data-testid=trend-grid] figure",
    (figs, color) =>
      figs.map((f) => {
        const c = f.querySelector("canvas");
        const ctx = c.getContext("2d");
        const { data } = ctx.getImageData(0, 0, c.width, c.height);
        let ink = 0;
        for (let i = 0; i < data.length; i += 4) {
          if (Math.abs(data[i] - color[0]) < 12 && Math.abs(data[i + 1] - color[1]) < 12 && Math.abs(data[i + 2] - color[2]) < 12 && data[i + 3] > 200) ink++;
        }
        return { param: f.dataset.param, points: Number(f.dataset.points), ink };
      }),
    POINT,
  );
}

/** Per trend plot, the pixels of the temperature's line and axis: its colour rgba(194, 65, 12, 0.55)
 * (the canvas is transparent, so a pixel keeps the colour it was drawn in, and its alpha). */
async function temperatureInk(page) {
  return page.$$eval("[data-testid=trend-grid] figure", (figs) =>
    figs.map((f) => {
      const c = f.querySelector("canvas");
      const { data } = c.getContext("2d").getImageData(0, 0, c.width, c.height);
      let ink = 0;
      for (let i = 0; i < data.length; i += 4) {
        if (Math.abs(data[i] - 194) < 12 && Math.abs(data[i + 1] - 65) < 12 && Math.abs(data[i + 2] - 12) < 12 && data[i + 3] > 60) ink++;
      }
      return ink;
    }),
  );
}

describe("actuator page", () => {
  it("draws the six trend plots with one point per accepted test", async () => {
    const id = "EMA-0002";
    const trend = await apiGet(server.url, `api/v1/actuators/${id}/trend`);
    const page = await open(`/actuators/${id}`);
    await page.waitForSelector("[data-testid=trend-grid][data-drawn=change]");
    const plots = await canvasInk(page);
    assert.deepEqual(plots.map((p) => p.param), ["R", "L", "D", "J", "Kt", "Ke"]);
    for (const p of plots) {
      const expected = trend.parameters[p.param].change_pct.filter((v, i) => v !== null && trend.accepted[i]).length;
      assert.equal(p.points, expected, `${p.param}: points drawn`);
      assert.equal(expected, seed.tests[id], `${p.param}: every test of ${id} is accepted and plotted`);
      assert.ok(p.ink > 10 * expected, `${p.param}: the canvas shows the points (${p.ink} px)`);
    }
    // the fit of the latest test: measured and model current and speed, with R_T^2
    await page.waitForSelector("[data-testid=signal-current] canvas");
    assert.match(await page.textContent("[data-testid=signal-current]"), /RT2 = \d\d\.\d %/);
    assert.match(await page.textContent("[data-testid=signal-speed]"), /RT2 = \d\d\.\d %/);
    // why this status, in words, from the latest test's assessment (friction at alarm)
    const why = page.locator("[data-testid=why-status] li[data-param=D]");
    await why.waitFor();
    assert.match(await why.textContent(), /^D \+\d+\.\d %: past its ±\d+ % alarm threshold with confidence\.$/);
    // the latest test is read once for the status in words and the signals' heading
    const reads = await page.evaluate(() =>
      performance.getEntriesByType("resource").filter((e) => /\/api\/v1\/tests\/[^/?]+$/.test(e.name)).length,
    );
    assert.equal(reads, 1, "GET /tests/{uid} once");
    await page.waitForTimeout(150);
    await page.screenshot({ path: join(SCREENSHOTS, "actuator.png"), fullPage: true });

    await page.click("[data-testid=mode-absolute]");
    await page.waitForSelector("[data-testid=trend-grid][data-drawn=absolute]");
    const abs = await canvasInk(page);
    assert.deepEqual(abs.map((p) => p.points), plots.map((p) => p.points), "same points in SI units");
    assert.ok(abs.every((p) => p.ink > 0));
    assert.match(await page.textContent("[data-testid=trend-L]"), /\[mH\]/);
    await page.screenshot({ path: join(SCREENSHOTS, "actuator-absolute.png"), fullPage: false });
    page.assertNoErrors();
    await page.context().close();
  });

  it("zooms the six plots together: range presets, drag to zoom, double-click back, hover readout", async () => {
    const id = "EMA-0002";
    const trend = await apiGet(server.url, `api/v1/actuators/${id}/trend`);
    const x = trend.t.map((t) => Date.parse(t) / 1000);
    const plotted = (p, lo, hi) => x.filter((t, i) => t >= lo && t <= hi && trend.accepted[i] && trend.parameters[p].change_pct[i] !== null).length;
    const page = await open(`/actuators/${id}`);
    const grid = "[data-testid=trend-grid]";
    await page.waitForSelector(`${grid}[data-drawn=change]`);
    /** The window the grid shows, and each plot's points drawn in it. */
    const state = () =>
      page.$eval(grid, (g) => ({
        range: g.dataset.range,
        lo: Number(g.dataset.xMin),
        hi: Number(g.dataset.xMax),
        points: [...g.querySelectorAll("figure")].map((f) => [f.dataset.param, Number(f.dataset.points)]),
      }));
    const check = async (what) => {
      const s = await state();
      for (const [p, n] of s.points) assert.equal(n, plotted(p, s.lo, s.hi), `${what}: ${p} draws the points of its window`);
      return s;
    };
    const all = await check("all");
    assert.equal(all.range, "all");
    assert.equal(all.points.find(([p]) => p === "D")[1], seed.tests[id]);

    // a week: the plots end at the newest test and hold that week's tests
    await page.click("[data-testid=range-week]");
    await page.waitForSelector(`${grid}[data-range=week]`);
    const week = await check("week");
    const newest = x[x.length - 1];
    assert.ok(Math.abs(week.lo - (newest - 7 * 86400)) <= 1, "the week ends at the newest test");
    const inWeek = week.points.find(([p]) => p === "D")[1];
    assert.ok(inWeek >= 1 && inWeek < seed.tests[id], `a week holds some tests, not all (${inWeek})`);
    assert.equal(await page.getAttribute("[data-testid=range-week]", "aria-checked"), "true");
    assert.match(await page.evaluate(() => location.hash), /range=week/);
    assert.ok((await canvasInk(page)).every((p) => p.ink > 0), "the zoomed plots show their points");

    // drag across the middle of the R plot: all six follow its window
    await page.click("[data-testid=range-all]");
    await page.waitForSelector(`${grid}[data-range=all]`);
    await page.locator("[data-testid=trend-R] .u-over").scrollIntoViewIfNeeded();
    const over = await page.locator("[data-testid=trend-R] .u-over").boundingBox();
    const y = over.y + over.height / 2;
    await page.mouse.move(over.x + over.width * 0.3, y);
    await page.mouse.down();
    await page.mouse.move(over.x + over.width * 0.5, y, { steps: 8 });
    await page.mouse.move(over.x + over.width * 0.7, y, { steps: 8 });
    await page.mouse.up();
    await page.waitForFunction(() => /^\d+-\d+$/.test(document.querySelector("[data-testid=trend-grid]")?.dataset.range ?? ""));
    const zoom = await check("dragged");
    const span = all.hi - all.lo;
    assert.ok(Math.abs(zoom.lo - (all.lo + 0.3 * span)) < 0.02 * span && Math.abs(zoom.hi - (all.lo + 0.7 * span)) < 0.02 * span, "the window is the dragged stretch");
    const n = zoom.points.map(([, k]) => k);
    assert.ok(n[0] > 0 && n[0] < seed.tests[id], `the window holds some of the tests (${n[0]})`);
    assert.match(await page.textContent("[data-testid=range-note]"), /Zoomed to .* – /);
    // the window survives a reload (it is in the URL)
    await page.reload();
    await page.waitForSelector(`${grid}[data-drawn=change]`);
    assert.deepEqual((await state()).range, zoom.range);

    // hover: time, value ± std, the baseline, the status
    await page.locator("[data-testid=trend-D] .u-over").scrollIntoViewIfNeeded();
    const box = await page.locator("[data-testid=trend-D] .u-over").boundingBox();
    await page.mouse.move(box.x + box.width * 0.5, box.y + box.height / 2);
    const readout = (await page.textContent("[data-testid=readout-D]")).replace(/\s/g, " ");
    assert.match(readout, /^\d+ \w{3} \d{4} \d\d:\d\d UTC: [+−-]?\d+\.\d % ± \d+\.\d % · baseline \d.* ×10⁻⁴ N·m·s\/rad · (ok|watch|alarm)$/, readout);

    // a double-click shows every test again
    await page.mouse.dblclick(box.x + box.width * 0.5, box.y + box.height / 2);
    await page.waitForSelector(`${grid}[data-range=all]`);
    await check("after the double-click");
    page.assertNoErrors();
    await page.context().close();
  });

  it("marks the baseline change and lists refused tests with their reasons", async () => {
    const page = await open("/actuators/EMA-0005");
    await page.waitForSelector("[data-testid=trend-grid][data-drawn=change]");
    const refused = page.locator("[data-testid=test-row][data-accepted=false]");
    await refused.first().waitFor();
    assert.match(await refused.first().textContent(), /refused.*at least 1 s is needed/);
    const plots = await canvasInk(page);
    assert.ok(plots.every((p) => p.points === seed.tests["EMA-0005"] - 1), "the refused test is not plotted");
    await page.context().close();

    const p6 = await open("/actuators/EMA-0006");
    await p6.waitForSelector("[data-testid=trend-grid][data-drawn=change]");
    const label = await p6.getAttribute("[data-testid=trend-D] .trend-canvas", "aria-label");
    assert.match(label, /1 baseline change/);
    assert.match(await p6.textContent(".baselines"), /brake adjusted/);
    await p6.screenshot({ path: join(SCREENSHOTS, "actuator-rebaselined.png") });
    p6.assertNoErrors();
    await p6.context().close();
  });

  it("draws the winding temperature as a faint line on its own axis where the tests carry one", async () => {
    const id = "EMA-0005";
    const trend = await apiGet(server.url, `api/v1/actuators/${id}/trend`);
    const withTemp = trend.temperature_c.filter((t) => t !== null).length;
    assert.equal(withTemp, seed.temperatures[id].length, "every test of EMA-0005 has its temperature");
    const page = await open(`/actuators/${id}`);
    await page.waitForSelector("[data-testid=trend-grid][data-drawn=change]");
    const figs = await page.$$eval("[data-testid=trend-grid] figure", (fs) =>
      fs.map((f) => ({
        param: f.dataset.param,
        temps: Number(f.dataset.temperaturePoints),
        label: f.querySelector(".trend-canvas").getAttribute("aria-label"),
      })),
    );
    for (const f of figs) {
      assert.equal(f.temps, withTemp, `${f.param}: the temperature series has every test's temperature`);
      assert.match(f.label, new RegExp(`winding temperature of ${withTemp} test\\(s\\)`));
    }
    assert.ok(await page.isVisible("[data-testid=legend-temperature]"), "the legend has the temperature");
    const tempInk = await temperatureInk(page);
    assert.ok(tempInk.every((n) => n > 200), `the temperature line and its axis are drawn (${tempInk} px)`);
    await page.context().close();

    // an actuator tested without temperatures draws none, and has no such legend
    const other = await open("/actuators/EMA-0002");
    await other.waitForSelector("[data-testid=trend-grid][data-drawn=change]");
    assert.deepEqual(await temperatureInk(other), [0, 0, 0, 0, 0, 0]);
    assert.equal(await other.locator("[data-testid=legend-temperature]").count(), 0);
    other.assertNoErrors();
    await other.context().close();
  });

  it("reads at a tablet's width", async () => {
    const page = await open("/actuators/EMA-0003", { width: 820, height: 1180 });
    await page.waitForSelector("[data-testid=trend-grid][data-drawn=change]");
    await page.waitForSelector("[data-testid=signal-current] canvas");
    const overflow = await page.evaluate(() => document.documentElement.scrollWidth - document.documentElement.clientWidth);
    assert.ok(overflow <= 0, `no sideways scrolling of the page (${overflow} px)`);
    await page.screenshot({ path: join(SCREENSHOTS, "actuator-tablet.png"), fullPage: true });
    await page.context().close();
  });

  it("shows the closed-loop identification card: the four load parameters and their level", async () => {
    const loop = await apiGet(server.url, "api/v1/actuators/EMA-0001/loop-trend");
    assert.equal(loop.count, seed.loop_tests["EMA-0001"]);
    const page = await open("/actuators/EMA-0001");
    await page.waitForSelector("[data-testid=loop-table]");
    const shown = await page.$$eval("[data-testid=loop-table] tbody tr", (trs) =>
      trs.map((tr) => ({ param: tr.dataset.param, cells: [...tr.querySelectorAll("td")].map((td) => td.textContent.trim()) })),
    );
    assert.deepEqual(shown.map((r) => r.param), ["mass_kg", "viscous_Ns_per_m", "coulomb_N", "offset_N"]);
    const last = loop.points.at(-1);
    // the newest mass as the API has it, to the card's four significant figures
    const mass = Number(shown[0].cells[0].replace(/[^0-9.]/g, ""));
    assert.ok(Math.abs(mass - last.parameters.mass_kg) <= 1, `mass ${mass} vs ${last.parameters.mass_kg}`);
    assert.equal(shown[3].cells[4], "not judged", "the offset is trended, not judged");
    assert.equal(await page.getAttribute("[data-testid=loop-level]", "data-level"), loop.level);
    assert.equal(loop.level, "ok");
    await page.locator("[data-testid=loop-card]").screenshot({ path: join(SCREENSHOTS, "actuator-loop.png") });
    page.assertNoErrors();
    await page.context().close();

    const none = await open("/actuators/EMA-0003");
    await none.waitForSelector("[data-testid=loop-card] [data-testid=empty]");
    assert.match(await none.textContent("[data-testid=loop-card]"), /No closed-loop test yet/);
    none.assertNoErrors();
    await none.context().close();
  });
});

describe("like units", () => {
  /** A number as the page formats it ("3.600e−4", "1.25") back to a number. */
  const num = (text) => Number(text.replace(/\u2212/g, "-").replace(/[^0-9eE.+-]/g, ""));
  /** Equal to `significant` digits, as the page rounds (4 for values, 2 for the spread). */
  const close = (got, want, what, significant = 4) =>
    assert.ok(Math.abs(got - want) <= 0.51 * 10 ** (1 - significant) * Math.abs(want), `${what}: page ${got}, API ${want}`);

  it("shows each model's distribution over its units with the API's numbers", async () => {
    const models = await apiGet(server.url, "api/v1/fleet/models");
    const names = [...new Set(Object.values(seed.models))].sort();
    assert.deepEqual(models.data.map((m) => m.model), names);
    const page = await open("/");
    await page.waitForSelector("[data-testid=models]");
    for (const name of names) {
      const card = page.locator(`[data-testid=model][data-model="${name}"]`);
      await card.waitFor();
      const api = await apiGet(server.url, `api/v1/fleet/models/${encodeURIComponent(name)}`);
      const units = Object.entries(seed.models).filter(([, m]) => m === name).length;
      assert.equal(api.n_units, units, `${name}: units in the API`);
      assert.match(await card.locator("h3").textContent(), new RegExp(`${units} units`));
      const shown = await card.locator("tbody tr").evaluateAll((trs) =>
        trs.map((tr) => ({ p: tr.dataset.param, cells: [...tr.querySelectorAll("td")].map((td) => td.textContent) })),
      );
      assert.deepEqual(shown.map((r) => r.p), ["R", "L", "D", "J", "Kt", "Ke"].filter((p) => api.parameters[p]));
      for (const { p, cells } of shown) {
        const q = api.parameters[p];
        // The cells after the parameter's name: units, median, robust spread [%], range.
        assert.equal(Number(cells[0]), q.n, `${name} ${p}: units with a value`);
        close(num(cells[1]), q.median, `${name} ${p} median`);
        close(num(cells[2]), (100 * q.scale) / q.median, `${name} ${p} robust spread [%]`, 2);
        const [lo, hi] = cells[3].split("–").map(num);
        close(lo, q.min, `${name} ${p} min`);
        close(hi, q.max, `${name} ${p} max`);
      }
      const outliers = api.units.filter((u) => u.outlier).map((u) => u.actuator_id);
      const text = await card.locator("[data-testid=model-outliers]").textContent();
      if (outliers.length === 0) assert.equal(text, "No outlier.");
      else for (const id of outliers) assert.match(text, new RegExp(id));
    }
    // The model select keeps one model's units, as GET /actuators?model= does, and says so in the URL.
    for (const name of names) {
      await page.selectOption("[data-testid=model-select]", name);
      const want = (await apiGet(server.url, `api/v1/actuators?model=${encodeURIComponent(name)}&sort=actuator_id`)).data.map((a) => a.actuator_id);
      assert.deepEqual(want, Object.keys(seed.models).filter((id) => seed.models[id] === name).sort());
      const got = await waitRows(page, (r) => r.length === want.length && r.every((x) => want.includes(x.id)), `model ${name}`);
      assert.deepEqual(got.map((r) => r.id).sort(), want);
      assert.match(decodeURIComponent(await page.evaluate(() => location.hash)), new RegExp(`model=${name}`));
    }
    await page.selectOption("[data-testid=model-select]", "");
    await waitRows(page, (r) => r.length === Object.keys(seed.status).length, "every model again");
    page.assertNoErrors();
    await page.context().close();
  });
});

describe("actuator page, changing actuator", () => {
  const only = (id) => new RegExp(`/api/v1/actuators/${id}(/|\\?|$)`);

  it("never shows one actuator's data under another's name, with a slow and a failing API", async () => {
    const page = await open("/actuators/EMA-0002");
    await page.waitForSelector("[data-testid=actuator-page][data-actuator=EMA-0002] [data-testid=request-test]");
    // a slow API: EMA-0003's answers wait until released
    let release;
    const gate = new Promise((r) => {
      release = r;
    });
    await page.route(only("EMA-0003"), async (route) => {
      await gate;
      await route.continue();
    });
    await page.evaluate(() => {
      location.hash = "#/actuators/EMA-0003";
    });
    await page.waitForSelector("[data-testid=actuator-loading][data-actuator-loading=EMA-0003]");
    assert.equal(await page.locator("[data-testid=actuator-page]").count(), 0, "EMA-0002's page is gone");
    assert.equal(await page.locator("[data-testid=request-test], [data-testid=rebaseline], .act-head").count(), 0, "no buttons of another actuator");
    assert.match(await page.textContent(".breadcrumb"), /EMA-0003/);
    assert.doesNotMatch(await page.textContent("main"), /EMA-0002/);
    release();
    await page.waitForSelector("[data-testid=actuator-page][data-actuator=EMA-0003]");
    assert.match(await page.textContent("#act-title"), /EMA-0003/);
    const a3 = await apiGet(server.url, "api/v1/actuators/EMA-0003");
    assert.equal(await page.getAttribute(".act-status .badge", "data-status"), a3.status, "EMA-0003's own status");

    // a failing API: the page says so under the new name, and shows nothing of the old one
    await page.route(only("EMA-0004"), (route) =>
      route.fulfill({
        status: 503,
        contentType: "application/problem+json",
        body: JSON.stringify({ type: "about:blank", title: "Service Unavailable", status: 503, detail: "the backend is restarting" }),
      }),
    );
    await page.evaluate(() => {
      location.hash = "#/actuators/EMA-0004";
    });
    await page.waitForSelector("main [data-testid=error]");
    assert.match(await page.textContent("main [data-testid=error]"), /the backend is restarting/);
    assert.match(await page.textContent(".breadcrumb"), /EMA-0004/);
    assert.equal(await page.locator("[data-testid=actuator-page], [data-testid=request-test], [data-testid=rebaseline]").count(), 0);
    assert.doesNotMatch(await page.textContent("main"), /EMA-0003/);
    // and back to a working one
    await page.unroute(only("EMA-0004"));
    await page.evaluate(() => {
      location.hash = "#/actuators/EMA-0005";
    });
    await page.waitForSelector("[data-testid=actuator-page][data-actuator=EMA-0005]");
    await page.context().close();
  });
});

describe("actions", () => {
  it("refuses an action without a key, in the page, with the server's reason", async () => {
    const alarm = seed.alarms.find((a) => a.actuator_id === "EMA-0003");
    const page = await open("/actuators/EMA-0003");
    await page.click(`[data-alarm="${alarm.alarm_id}"] [data-testid=ack]`);
    await page.fill("dialog[open] textarea[name=comment]", "checking the harness connector");
    await page.click("dialog[open] button[type=submit]");
    const error = page.locator("dialog[open] [data-testid=error]");
    await error.waitFor();
    const text = await error.textContent();
    assert.match(text, /Not acknowledged/);
    assert.match(text, /ack alarm needs an API key \(Authorization: Bearer <key>\)/);
    assert.match(text, /Sign in with an API key/);
    assert.ok(await error.getByRole("button", { name: "Sign in" }).isVisible());
    await page.screenshot({ path: join(SCREENSHOTS, "refused-without-key.png") });
    await page.keyboard.press("Escape");
    const still = await apiGet(server.url, `api/v1/alarms/${alarm.alarm_id}`);
    assert.equal(still.state, "active_unacknowledged", "nothing changed in the API");

    // a test request is not offered without a key: the button is disabled and says why
    assert.equal(await page.isDisabled("[data-testid=request-test]"), true);
    assert.match(await page.textContent("[data-testid=request-why]"), /Requesting a test needs a maintainer key/);

    // a viewer key is refused with 403 and says which role it would need
    await signIn(page, seed.keys.viewer);
    await page.waitForSelector("[data-testid=auth] .key-badge");
    await page.click(`[data-alarm="${alarm.alarm_id}"] [data-testid=ack]`);
    await page.fill("dialog[open] textarea[name=comment]", "x");
    await page.click("dialog[open] button[type=submit]");
    await page.locator("dialog[open] [data-testid=error]").waitFor();
    assert.match(await page.textContent("dialog[open] [data-testid=error]"), /a viewer key may not ack alarm/);
    await page.keyboard.press("Escape");
    assert.equal(await page.isDisabled("[data-testid=request-test]"), true);
    assert.match(await page.textContent("[data-testid=request-why]"), /a viewer key may not do this/);
    page.assertNoErrors();
    await page.context().close();
  });

  it("refuses a sign-in with an unknown key", async () => {
    const page = await open("/");
    await signIn(page, "ema_ma_not-a-real-key");
    await page.locator("dialog[open] [data-testid=error]").waitFor();
    assert.match(await page.textContent("dialog[open] [data-testid=error]"), /the API key is unknown or revoked/);
    assert.equal(await page.evaluate(() => sessionStorage.getItem("ema.apiKey")), null);
    await page.context().close();
  });

  it("acknowledges an alarm from the alarms page, and the API has it", async () => {
    const alarm = seed.alarms.find((a) => a.actuator_id === "EMA-0002");
    const page = await open("/alarms");
    await page.waitForSelector("[data-testid=alarm-row]");
    assert.equal(await page.locator("[data-testid=alarm-row]").count(), seed.alarms.length);
    await signIn(page, seed.keys.maintainer);
    await page.waitForSelector("[data-testid=auth] .key-badge");
    assert.match(await page.textContent("[data-testid=auth]"), /maintainer/);
    assert.equal(await page.evaluate(() => sessionStorage.getItem("ema.apiKey")), seed.keys.maintainer);

    const row = page.locator(`[data-testid=alarm-row][data-alarm="${alarm.alarm_id}"]`);
    await row.locator("[data-testid=ack]").click();
    // the comment is required
    await page.click("dialog[open] button[type=submit]");
    assert.match(await page.textContent("dialog[open] #ack-comment-hint"), /Write a comment/);
    assert.equal((await apiGet(server.url, `api/v1/alarms/${alarm.alarm_id}`)).state, "active_unacknowledged");
    await page.fill("dialog[open] textarea[name=comment]", "brake inspection booked for Monday");
    await page.click("dialog[open] button[type=submit]");
    await page.waitForSelector(`[data-testid=alarm-row][data-alarm="${alarm.alarm_id}"][data-state=active_acknowledged]`);
    assert.equal(await page.locator("dialog[open]").count(), 0);

    const now = await apiGet(server.url, `api/v1/alarms/${alarm.alarm_id}`);
    assert.equal(now.state, "active_acknowledged");
    assert.equal(now.comment, "brake inspection booked for Monday");
    assert.match(now.acknowledged_by, /^e2e maintainer/);
    // who did what, in the page's history
    await page.waitForSelector(`#history-${alarm.alarm_id} [data-testid=timeline] .ev-acknowledged`);
    const history = await page.textContent(`#history-${alarm.alarm_id}`);
    assert.match(history, /Raised.*by system/);
    assert.match(history, /Acknowledged.*by e2e maintainer.*brake inspection booked for Monday/);

    // filters by state and severity
    await page.click("[data-testid=state-active_acknowledged]");
    await page.waitForFunction(() => [...document.querySelectorAll("[data-testid=alarm-row]")].every((r) => r.dataset.state === "active_acknowledged"));
    assert.equal(await page.locator("[data-testid=alarm-row]").count(), 1);
    await page.click("[data-testid=state-active_acknowledged]");
    await page.click("[data-testid=severity-watch]");
    await page.waitForFunction(() => {
      const r = [...document.querySelectorAll("[data-testid=alarm-row]")];
      return r.length > 0 && r.every((x) => x.dataset.severity === "watch");
    });
    await page.click("[data-testid=severity-watch]");
    await page.waitForFunction((n) => document.querySelectorAll("[data-testid=alarm-row]").length === n, seed.alarms.length);
    // open another alarm's history for the picture
    const cleared = seed.alarms.find((a) => a.actuator_id === "EMA-0006");
    await page.click(`[data-testid=alarm-row][data-alarm="${cleared.alarm_id}"] [data-testid=history]`);
    await page.waitForSelector(`#history-${cleared.alarm_id} [data-testid=timeline]`);
    await page.mouse.move(0, 0);
    await page.waitForTimeout(5200); // let the toast go
    await page.screenshot({ path: join(SCREENSHOTS, "alarms.png"), fullPage: true });
    page.assertNoErrors();
    await page.context().close();
  });

  it("is usable from the keyboard alone", async () => {
    const page = await open("/");
    await rows(page);
    // skip link, then the main navigation, then into the page
    await page.keyboard.press("Tab");
    assert.equal(await page.evaluate(() => document.activeElement?.textContent), "Skip to content");
    await page.keyboard.press("Enter");
    const focusables = [];
    for (let i = 0; i < 30; i++) {
      await page.keyboard.press("Tab");
      focusables.push(await page.evaluate(() => document.activeElement?.getAttribute("data-testid") ?? document.activeElement?.textContent?.trim()));
    }
    assert.ok(focusables.includes("summary-alarm"), "status filters take focus");
    assert.ok(focusables.includes("search"), "search takes focus");
    assert.ok(focusables.includes("sort-worst_change_pct"), "sorting takes focus");
    assert.ok(focusables.includes("EMA-0002"), "actuator links take focus");
    // open an actuator with Enter on its link
    await page.focus("a.actuator-link >> text=EMA-0002");
    await page.keyboard.press("Enter");
    await page.waitForSelector("[data-testid=actuator-page][data-actuator=EMA-0002]");
    await page.context().close();
  });
});

describe("maintenance", () => {
  it("re-baselines with a reason, requests a test, and links the live view", async () => {
    const rerun = encodeURIComponent("http://127.0.0.1:9090/?actuator={actuator_id}");
    const gwJson = { Authorization: `Bearer ${seed.keys.gateway}`, "Content-Type": "application/json" };
    const report = (ids) =>
      fetch(new URL("api/v1/live-loops", server.url), { method: "PUT", headers: gwJson, body: JSON.stringify({ actuator_ids: ids, ttl_s: 3600 }) });
    // no gateway runs its loop: no live view to offer, and the page says why
    assert.equal((await report([])).status, 200);
    let page = await open("/actuators/EMA-0001", { query: `?rerun=${rerun}` });
    await page.waitForSelector("[data-testid=no-live-loop]");
    assert.match(await page.textContent("[data-testid=no-live-loop]"), /no gateway runs EMA-0001 in closed loop/);
    assert.equal(await page.locator("[data-testid=live-view], [data-testid=live-view-setup]").count(), 0);
    await page.context().close();
    // the gateway reports that it runs EMA-0001 closed loop: the link is there
    assert.equal((await report(["EMA-0001"])).status, 200);
    page = await open("/actuators/EMA-0001", { query: `?rerun=${rerun}` });
    await page.waitForSelector("[data-testid=trend-grid][data-drawn=change]");
    await page.waitForSelector("[data-testid=live-view]");
    assert.equal(await page.getAttribute("[data-testid=live-view]", "href"), "http://127.0.0.1:9090/?actuator=EMA-0001");
    assert.equal(await page.getAttribute("[data-testid=live-view]", "title"), "closed loop on e2e gateway");
    assert.equal(await page.locator("[data-testid=no-live-loop]").count(), 0);
    await signIn(page, seed.keys.maintainer);
    await page.waitForSelector("[data-testid=auth] .key-badge");
    await page.waitForSelector("[data-testid=trend-grid][data-drawn=change]");

    await page.click("[data-testid=request-test]");
    await page.waitForSelector(".act-head .callout-ok");
    assert.match(await page.textContent(".act-head .callout-ok"), /Test request #\d+ is pending/);
    const requests = await apiGet(server.url, "api/v1/test-requests?actuator_id=EMA-0001", seed.keys.maintainer);
    assert.equal(requests.count, 1);
    assert.equal(requests.data[0].state, "pending");
    assert.match(requests.data[0].requested_by, /^e2e maintainer/);
    // the callout follows the request: claimed by the gateway, then done with its test
    const rid = requests.data[0].request_id;
    const gw = { Authorization: `Bearer ${seed.keys.gateway}`, "Content-Type": "application/json" };
    const claimed = await fetch(new URL(`api/v1/test-requests/${rid}/claim`, server.url), { method: "POST", headers: gw });
    assert.equal(claimed.status, 200, await claimed.text());
    await page.waitForSelector("[data-testid=request-callout][data-state=running]", { timeout: 10_000 });
    assert.match(await page.textContent("[data-testid=request-callout]"), /running: claimed by e2e gateway/);
    const uid = (await apiGet(server.url, "api/v1/actuators/EMA-0001/tests?limit=1")).data[0].test_uid;
    const completed = await fetch(new URL(`api/v1/test-requests/${rid}/complete`, server.url), {
      method: "POST",
      headers: gw,
      body: JSON.stringify({ ok: true, test_uid: uid }),
    });
    assert.equal(completed.status, 200, await completed.text());
    await page.waitForSelector("[data-testid=request-callout][data-state=done]", { timeout: 10_000 });
    assert.ok((await page.textContent("[data-testid=request-callout]")).includes(uid));

    await page.click("[data-testid=rebaseline]");
    const submit = page.locator("dialog[open] button[type=submit]");
    assert.equal(await submit.isDisabled(), true, "a reason is required");
    await page.fill("dialog[open] input[name=reason]", "ballscrew replaced");
    await submit.click();
    await page.waitForFunction(() => document.querySelector(".stats")?.textContent?.includes("forming"));
    const baselines = await apiGet(server.url, "api/v1/actuators/EMA-0001/baselines");
    assert.equal(baselines.data[0].state, "forming");
    assert.equal(baselines.data[0].reason, "ballscrew replaced");
    const a = await apiGet(server.url, "api/v1/actuators/EMA-0001");
    assert.equal(a.status, "unknown");
    await page.waitForSelector("[data-testid=actuator-page] .badge-unknown");
    page.assertNoErrors();
    await page.context().close();
  });
});

describe("first run", () => {
  it("asks for a key when public reads are off, then explains how to connect a gateway", async () => {
    const context = await browser.newContext({ viewport: { width: 1440, height: 900 } });
    const page = await context.newPage();
    await page.goto(empty.url);
    await page.waitForSelector("[data-testid=error]");
    assert.match(await page.textContent("[data-testid=error]"), /this read needs an API key/);
    await page.locator("[data-testid=error]").getByRole("button", { name: "Sign in" }).click();
    assert.match(await page.textContent("[data-testid=signin-reason]"), /needs an API key/);
    await page.fill("dialog[open] input[name=api-key]", emptyKey);
    await page.click("dialog[open] button[type=submit]");
    await page.waitForSelector("[data-testid=empty]");
    const text = await page.textContent("[data-testid=empty]");
    assert.match(text, /No actuators yet/);
    assert.match(text, /ema keys create --role gateway/);
    assert.ok(text.includes(`ema gateway --backend ${empty.url.replace(/\/$/, "")} --api-key KEY`), text);
    await page.mouse.move(0, 0);
    await page.waitForTimeout(5200);
    await page.screenshot({ path: join(SCREENSHOTS, "empty-fleet.png") });
    await context.close();
  });
});

/** axe-core's violations on the page as it stands (WCAG 2 A/AA and best practices). */
async function axeViolations(page) {
  // Evaluated through the browser's debugging protocol, which the page's Content-Security-Policy
  // does not govern (an injected <script> would be refused as inline: the policy is tested too).
  await page.evaluate(AXE_SOURCE);
  return page.evaluate(async () => {
    const r = await window.axe.run(document, { resultTypes: ["violations"] });
    return r.violations.map((v) => ({
      id: v.id,
      impact: v.impact,
      nodes: v.nodes.slice(0, 4).map((n) => `${n.target.join(" ")}: ${(n.failureSummary ?? "").replace(/\s+/g, " ").slice(0, 240)}`),
    }));
  });
}

/** The outermost elements that reach past the right edge and are not inside a scrolling box
 * (what makes the page wider than the screen). */
function overflowing(page, width) {
  return page.evaluate((w) => {
    const clipped = (el) => {
      for (let a = el.parentElement; a && a !== document.body; a = a.parentElement) {
        if (["auto", "scroll", "hidden", "clip"].includes(getComputedStyle(a).overflowX)) return true;
      }
      return false;
    };
    const out = [];
    for (const el of document.querySelectorAll("body *")) {
      const r = el.getBoundingClientRect();
      if (r.right <= w + 0.5 || r.width === 0 || clipped(el)) continue;
      const p = el.parentElement?.getBoundingClientRect();
      if (p && p.right > w + 0.5) continue;
      out.push(`${el.tagName.toLowerCase()}.${[...el.classList].join(".")} in ${el.parentElement?.className} (${Math.round(r.left)}-${Math.round(r.right)})`);
    }
    return out.slice(0, 8).join("; ");
  }, width);
}

/** Boxes that scroll sideways inside the page (a table too wide for a phone, in its own scroller). */
function sidewaysScrollers(page) {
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

/** Every page in the states a user meets, at a desktop's and a phone's width. */
const PAGES = [
  { name: "fleet", path: "/", ready: "[data-testid=fleet-table][data-ready=true]" },
  { name: "actuator", path: "/actuators/EMA-0002", ready: "[data-testid=trend-grid][data-drawn=change]" },
  { name: "actuator-rebaselined", path: "/actuators/EMA-0006", ready: "[data-testid=trend-grid][data-drawn=change]" },
  { name: "alarms", path: "/alarms", ready: "[data-testid=alarm-row]" },
  { name: "sign-in", path: "/", ready: "[data-testid=fleet-table][data-ready=true]", then: async (page) => {
    await page.getByRole("button", { name: "Sign in" }).first().click();
    await page.waitForSelector("dialog[open] input[name=api-key]");
  } },
  { name: "not-found", path: "/no/such/page", ready: "main .empty" },
];

describe("accessibility and phones", () => {
  for (const width of [1440, 390]) {
    for (const p of PAGES) {
      it(`${p.name} at ${width} px: no axe-core violation${width === 390 ? ", no sideways overflow" : ""}`, async () => {
        const page = await open(p.path, { width, height: width === 390 ? 844 : 900 });
        await page.waitForSelector(p.ready);
        if (p.then) await p.then(page);
        // what folds away is checked open too (it must fit a phone as well)
        if (width === 390) await page.$$eval("main details:not([open])", (ds) => ds.forEach((d) => (d.open = true)));
        await page.waitForTimeout(200);
        const violations = await axeViolations(page);
        assert.deepEqual(violations, [], `axe-core on ${p.name} at ${width} px:\n${JSON.stringify(violations, null, 1)}`);
        if (width === 390) {
          const w = await page.evaluate(() => document.scrollingElement.scrollWidth);
          assert.ok(w <= 390, `${p.name}: the page is ${w} px wide at 390 px; too wide: ${await overflowing(page, 390)}`);
          assert.deepEqual(await sidewaysScrollers(page), [], `${p.name}: nothing scrolls sideways in its box at 390 px`);
          await page.screenshot({ path: join(SCREENSHOTS, `phone-${p.name}.png`), fullPage: p.name !== "sign-in" });
        }
        page.assertNoErrors();
        await page.context().close();
      });
    }
  }

  it("the first-run page (no public reads) at 1440 and 390 px", async () => {
    for (const width of [1440, 390]) {
      const context = await browser.newContext({ viewport: { width, height: 844 } });
      const page = await context.newPage();
      await page.goto(empty.url);
      await page.waitForSelector("[data-testid=error]");
      assert.deepEqual(await axeViolations(page), [], `axe-core on the first-run page at ${width} px`);
      const w = await page.evaluate(() => document.scrollingElement.scrollWidth);
      assert.ok(w <= width, `first run: ${w} px wide at ${width} px`);
      await context.close();
    }
  });
});

describe("forecast", () => {
  it("shows every actuator's time to alarm, or why there is none, as the API has it", async () => {
    const fleet = await apiGet(server.url, "api/v1/actuators?limit=100");
    const states = new Set();
    for (const a of fleet.data) {
      const page = await open(`/actuators/${a.actuator_id}`);
      await page.waitForSelector("[data-testid=trend-grid][data-drawn=change]");
      assert.ok(a.forecast, `${a.actuator_id} has a forecast in the API`);
      states.add(a.forecast.state);
      const tile = page.locator("[data-testid=forecast]");
      assert.equal(await tile.getAttribute("data-state"), a.forecast.state, a.actuator_id);
      const text = await tile.textContent();
      assert.ok(text.includes(a.forecast.reason), `${a.actuator_id}: "${text}" gives the reason "${a.forecast.reason}"`);
      if (a.forecast.state === "estimate") assert.match(text, /\d/);
      // each parameter's plot says its own
      for (const [p, f] of Object.entries(a.forecasts ?? {})) {
        const el = page.locator(`[data-testid=forecast-${p}]`);
        assert.equal(await el.getAttribute("data-state"), f.state, `${a.actuator_id} ${p}`);
        if (f.state !== "estimate" && f.state !== "alarm") assert.match(await el.textContent(), new RegExp(f.reason));
      }
      await page.context().close();
    }
    assert.ok(states.size >= 2, `several forecast states among the seeded actuators: ${[...states]}`);
  });
});

describe("REST API docs", () => {
  it("/docs and /redoc work with every request off the loopback blocked", async () => {
    const context = await browser.newContext({ viewport: { width: 1280, height: 900 } });
    const outside = [];
    await context.route(
      (url) => !["127.0.0.1", "localhost", "[::1]"].includes(url.hostname),
      (route) => {
        outside.push(route.request().url());
        return route.abort();
      },
    );
    const page = await context.newPage();
    await page.goto(`${server.url}docs`);
    await page.waitForSelector(".opblock", { timeout: 20_000 });
    const ops = await page.locator(".opblock").count();
    assert.ok(ops >= 20, `Swagger UI lists the operations (${ops})`);
    assert.match(await page.textContent(".opblock-summary-path >> nth=0"), /\/api\/v1\//);
    await page.goto(`${server.url}redoc`);
    await page.waitForSelector("[data-role='redoc-summary'], .api-content h1, h1", { timeout: 20_000 });
    await page.waitForFunction(() => document.body.textContent.includes("/api/v1/actuators"), null, { timeout: 20_000 });
    assert.deepEqual(outside, [], "no request tried to leave the machine");
    await context.close();
  });
});

describe("live view", () => {
  it("the Rerun web viewer the gateway serves loads and streams with nothing off the loopback", async () => {
    const viewer = await startViewer();
    const context = await browser.newContext({ viewport: { width: 1280, height: 800 } });
    const outside = [];
    const requests = [];
    await context.route("**/*", (route) => {
      const u = new URL(route.request().url());
      requests.push(u.href.slice(0, 100));
      if (!["127.0.0.1", "localhost", "[::1]"].includes(u.hostname)) {
        outside.push(u.href);
        return route.abort();
      }
      return route.continue();
    });
    try {
      const page = await context.newPage();
      const blocked = [];
      page.on("console", (m) => {
        const t = m.text();
        if (/Content Security Policy/.test(t)) blocked.push(t.slice(0, 160));
      });
      const stream = new URL(decodeURIComponent(new URL(viewer.url).searchParams.get("url")).replace(/^rerun\+/, ""));
      // The viewer is running once its Wasm reads the gateway's stream (a loaded 2-core machine
      // takes a while to compile 40 MB of Wasm: a guard, not a timing assertion).
      const reading = page.waitForRequest((r) => new URL(r.url()).port === stream.port && /ReadMessages/.test(r.url()), { timeout: 90_000 });
      await page.goto(viewer.url);
      await reading;
      await page.waitForTimeout(3000); // what it does once running: telemetry, the version check
      assert.equal(await page.evaluate(() => document.getElementById("the_canvas_id") !== null), true, "the viewer did not crash");
      assert.deepEqual(outside, [], `no request tried to leave the machine (the page's policy refused: ${blocked.join(" | ")})`);
      assert.ok(requests.some((u) => u.endsWith("re_viewer_bg.wasm")), "the Wasm came from the gateway's viewer");
    } finally {
      await context.close();
      await viewer.stop();
    }
  });
});

describe("seeding", () => {
  it("shows the history load's progress on the fleet page until it is done", async () => {
    const context = await browser.newContext({ viewport: { width: 1440, height: 900 } });
    const page = await context.newPage();
    let seeding = { done: 40, total: 360 }; // what the backend reports while `ema demo` seeds
    await page.route("**/api/v1/fleet/summary**", async (route) => {
      const response = await route.fetch();
      await route.fulfill({ response, json: { ...(await response.json()), seeding } });
    });
    await page.goto(server.url);
    await page.waitForSelector("[data-testid=seeding]");
    assert.match(await page.textContent("[data-testid=seeding]"), /Seeding history: 40 of 360 tests/);
    assert.equal(await page.getAttribute("[data-testid=seeding] progress", "value"), "40");
    seeding = { done: 200, total: 360 };
    await page.waitForFunction(() => /200 of 360/.test(document.querySelector("[data-testid=seeding]")?.textContent ?? ""));
    seeding = null; // all stored: the banner goes (the page refreshes every 2 s while seeding)
    await page.waitForSelector("[data-testid=seeding]", { state: "detached", timeout: 10_000 });
    await rows(page);
    await context.close();
  });
});
