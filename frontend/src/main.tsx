import "@fontsource-variable/inter/wght.css";
import "uplot/dist/uPlot.min.css";
// The style sheets, one per part of the page, each also imported by the modules that use it. They
// are listed here first, in cascade order: later sheets (responsive, print) adapt the rules of the
// earlier ones, and equal selectors must not change order with the order modules load in.
import "./styles/base.css";
import "./styles/topbar.css";
import "./styles/layout.css";
import "./styles/badges.css";
import "./styles/fleet.css";
import "./styles/tables.css";
import "./styles/states.css";
import "./styles/actuator.css";
import "./styles/trends.css";
import "./styles/alarms.css";
import "./styles/dialogs.css";
import "./styles/responsive.css";
import "./styles/print.css";
import "./styles/like-units.css";
import { render } from "preact";
import { createApi } from "./api/client";
import { App } from "./app";
import { KeyStore } from "./lib/auth";
import { initialRerunUrl, refreshPeriodMs } from "./lib/settings";

function storage(kind: "sessionStorage" | "localStorage"): Storage | null {
  try {
    return window[kind];
  } catch {
    return null;
  }
}

const keys = new KeyStore(storage("sessionStorage"));
const api = createApi({ baseUrl: new URL(".", location.href).href.replace(/\/$/, ""), getKey: () => keys.get() });
const rerun = initialRerunUrl(location.search, storage("localStorage"));

const refreshMs = refreshPeriodMs(location.search, 15_000);

render(<App api={api} keys={keys} initialRerun={rerun} refreshMs={refreshMs} />, document.getElementById("app")!);
