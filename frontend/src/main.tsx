import "@fontsource-variable/inter/wght.css";
import "uplot/dist/uPlot.min.css";
import "./styles.css";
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
