// End-to-end tests of the dashboard, part of e2e/dashboard.test.mjs (run it, not this file).
// Actions with a key (refusals, acknowledging alarms, the keyboard), maintenance, and the first run.

import assert from "node:assert/strict";
import { join } from "node:path";
import { describe, it } from "node:test";
import { apiGet, SCREENSHOTS } from "../lib.mjs";
import { seed, server, empty, emptyKey, browser, open, rows, signIn } from "./context.mjs";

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
    // the list of closed loops cannot be read: the page does not claim that no gateway runs it
    const failing = await open("/actuators/EMA-0001", { query: `?rerun=${rerun}` });
    await failing.route("**/api/v1/live-loops*", (r) =>
      r.fulfill({ status: 500, contentType: "application/problem+json", body: JSON.stringify({ title: "Internal Server Error", status: 500, detail: "the database is locked" }) }),
    );
    await failing.reload();
    await failing.waitForSelector("[data-testid=live-loop-unknown], [data-testid=no-live-loop]");
    assert.equal(await failing.locator("[data-testid=no-live-loop], [data-testid=live-view], [data-testid=live-view-setup]").count(), 0);
    assert.match(await failing.textContent("[data-testid=live-loop-unknown]"), /could not be read \(the database is locked\)/);
    await failing.context().close();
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
