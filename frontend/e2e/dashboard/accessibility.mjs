// End-to-end tests of the dashboard, part of e2e/dashboard.test.mjs (run it, not this file).
// Accessibility (axe-core) and phones: every page in the states a user meets, at 1440 and 390 px.

import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
import { join } from "node:path";
import { describe, it } from "node:test";
import { SCREENSHOTS } from "../lib.mjs";
import { empty, browser, open, server, sidewaysScrollers } from "./context.mjs";

const AXE_SOURCE = readFileSync(createRequire(import.meta.url).resolve("axe-core"), "utf8");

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

  it("the longest actuator id, name and model the API admits fit a phone", async () => {
    // EMA-0002, its name and its model as long as the API admits them, with no hyphen or space
    // to break at: the server's answers are rewritten on their way to the page, and the page's
    // requests back to the seeded names.
    const LONG = {
      "EMA-0002": `EMA_${"0".repeat(56)}0002`,
      "EMA-L5-24V": `EMA_L5_24V_${"X".repeat(53)}`,
      "right aileron, tail 42": `right_aileron_of_tail_42_${"n".repeat(100)}`,
    };
    const swap = (text, from, to) => Object.entries(LONG).reduce((t, [a, b]) => t.split(from(a, b)).join(to(a, b)), text);
    const context = await browser.newContext({ viewport: { width: 390, height: 844 } });
    await context.route("**/api/v1/**", async (route) => {
      const url = swap(route.request().url(), (a, b) => encodeURIComponent(b), (a) => encodeURIComponent(a));
      const response = await route.fetch({ url });
      const headers = { ...response.headers() };
      delete headers["content-length"];
      delete headers["content-encoding"];
      await route.fulfill({ response, headers, body: swap(await response.text(), (a) => a, (a, b) => b) });
    });
    const page = await context.newPage();
    for (const [path, ready] of [
      ["/", "[data-testid=model] tbody tr"],
      [`/actuators/${LONG["EMA-0002"]}`, "[data-testid=trend-grid][data-drawn=change]"],
      ["/alarms", "[data-testid=alarm-row]"],
    ]) {
      await page.goto(`${server.url}#${path}`);
      await page.waitForSelector(ready);
      await page.waitForFunction((id) => document.querySelector("main")?.textContent?.includes(id), LONG["EMA-0002"]);
      await page.$$eval("main details:not([open])", (ds) => ds.forEach((d) => (d.open = true)));
      const w = await page.evaluate(() => document.scrollingElement.scrollWidth);
      assert.ok(w <= 390, `${path}: the page is ${w} px wide at 390 px; too wide: ${await overflowing(page, 390)}`);
    }
    await context.close();
  });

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
