/// <reference types="vitest/config" />
import { defineConfig } from "vite";

// The dashboard is served by `ema serve` at `/` (same origin as the API); `npm run dev` proxies
// /api to a backend on :8000 (EMA_BACKEND overrides it).
export default defineConfig({
  base: "./",
  oxc: { jsx: { runtime: "automatic", importSource: "preact" } },
  build: {
    outDir: "dist",
    emptyOutDir: true,
    target: "es2022",
    sourcemap: false,
    chunkSizeWarningLimit: 300,
  },
  server: {
    proxy: { "/api": process.env.EMA_BACKEND ?? "http://127.0.0.1:8000" },
  },
  test: {
    include: ["src/**/*.test.ts", "src/**/*.test.tsx", "tests/**/*.test.ts"],
    environment: "node",
    testTimeout: 60_000,
  },
});
