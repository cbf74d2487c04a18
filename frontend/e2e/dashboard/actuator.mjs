// End-to-end tests of the dashboard, part of e2e/dashboard.test.mjs (run it, not this file).
// The actuator page: the six trend plots, zoom, baseline changes, temperature, the closed-loop card.

import assert from "node:assert/strict";
import { join } from "node:path";
import { describe, it } from "node:test";
import { apiGet, SCREENSHOTS } from "../lib.mjs";
import { seed, server, open } from "./context.mjs";

const POINT = [43, 89, 195]; // the trend points' colour (#2b59c3)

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
      // the grid's window is set before each plot has redrawn (a frame later, one plot after the
      // other): read until the plots agree with it, then assert (a bounded wait, not a time check)
      let s = await state();
      const agree = (st) => st.points.every(([p, n]) => n === plotted(p, st.lo, st.hi));
      for (let k = 0; k < 50 && !agree(s); k++) {
        await page.waitForTimeout(100);
        s = await state();
      }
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
    // uPlot moves its cursor on the next frame, and a plot that is built again after the reload
    // (its data completed) starts with an empty readout: hover until the readout holds a
    // complete text, at most five times, reading it in the same step as the check (two fresh
    // clones read it empty, once at once and once right after a non-empty wait)
    const pattern = /^\d+ \w{3} \d{4} \d\d:\d\d UTC: [+−-]?\d+\.\d % ± \d+\.\d % · baseline \d.* ×10⁻⁴ N·m·s\/rad · (ok|watch|alarm)$/;
    let readout = "";
    for (let attempt = 0; attempt < 5 && !pattern.test(readout); attempt += 1) {
      await page.mouse.move(box.x + box.width * (0.5 + 0.01 * attempt), box.y + box.height / 2);
      readout = await page
        .waitForFunction(
          (source) => {
            const text = (document.querySelector("[data-testid=readout-D]")?.textContent ?? "").replace(/\s/g, " ");
            return new RegExp(source).test(text) ? text : false;
          },
          pattern.source,
          { timeout: 2000 },
        )
        .then((handle) => handle.jsonValue(), () => readout);
    }
    assert.match(readout, pattern, readout);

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
