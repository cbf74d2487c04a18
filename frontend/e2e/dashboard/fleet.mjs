// End-to-end tests of the dashboard, part of e2e/dashboard.test.mjs (run it, not this file).
// The fleet overview: the list, its search, filters and sorting, refreshes, phone and tablet layouts.

import assert from "node:assert/strict";
import { join } from "node:path";
import { describe, it } from "node:test";
import { SCREENSHOTS } from "../lib.mjs";
import { seed, LABEL, open, rows, sidewaysScrollers, waitRows } from "./context.mjs";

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
