// End-to-end tests of the dashboard, part of e2e/dashboard.test.mjs (run it, not this file).
// The forecast tiles, the REST API docs and the live viewer with nothing off the loopback, the seeding banner.

import assert from "node:assert/strict";
import { describe, it } from "node:test";
import { apiGet, startViewer } from "../lib.mjs";
import { server, browser, open, rows } from "./context.mjs";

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
