import { execFileSync } from "node:child_process";
import { dirname, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { describe, expect, it } from "vitest";

const here = dirname(fileURLToPath(import.meta.url));

describe("the generated API client", () => {
  it("is current with the backend's OpenAPI document", () => {
    const script = resolve(here, "../scripts/generate-client.sh");
    let out = "";
    let status = 0;
    try {
      execFileSync("bash", [script, "--check"], { encoding: "utf8", stdio: "pipe" });
    } catch (e) {
      const err = e as { status: number; stderr: string };
      status = err.status;
      out = err.stderr;
    }
    expect(out).toBe("");
    expect(status).toBe(0);
  });
});
