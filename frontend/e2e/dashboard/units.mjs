// End-to-end tests of the dashboard, part of e2e/dashboard.test.mjs (run it, not this file).
// Like units (each model's distribution over its units) and changing actuator under a slow or failing API.

import assert from "node:assert/strict";
import { describe, it } from "node:test";
import { apiGet } from "../lib.mjs";
import { seed, server, open, waitRows } from "./context.mjs";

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
