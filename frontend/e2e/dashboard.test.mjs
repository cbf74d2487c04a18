// End-to-end tests of the dashboard in headless chromium against a real `ema serve`.
//
// The suite seeds its own SQLite database through the real pipeline (e2e/seed.py: simulated
// perturbation tests uploaded over the API), serves it on a free loopback port with public reads,
// and drives the built dashboard (frontend/dist). A second, empty server without public reads
// covers the first-run and sign-in states. Screenshots of every page go to docs/screenshots/.
//
// The suite is one process with one seed and two servers, started once by e2e/dashboard/context.mjs
// (imported first); the parts below, by topic, register their tests in this order.

import "./dashboard/context.mjs";
import "./dashboard/fleet.mjs";
import "./dashboard/actuator.mjs";
import "./dashboard/units.mjs";
import "./dashboard/actions.mjs";
import "./dashboard/accessibility.mjs";
import "./dashboard/services.mjs";
