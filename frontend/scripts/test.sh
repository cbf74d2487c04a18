#!/usr/bin/env bash
# The dashboard's whole test: install what is missing, build, unit tests, end-to-end tests.
#
#   frontend/scripts/test.sh            (from anywhere; `make test` calls it)
#
# Needs the repository's Python environment (.venv, for `ema serve` and the seeding) and Node.js
# 20+. Installs the npm packages from the lock file (npm ci) when node_modules is missing or
# stale, and Debian's chromium with apt-get when /usr/bin/chromium is absent. Exits non-zero on
# any failure. BENCH=1 also runs the performance bench (npm run bench).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
root="$(cd "$here/.." && pwd)"
cd "$here"

step() { printf '\n== %s\n' "$*"; }

if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  echo "frontend: Node.js 20+ and npm are needed (apt-get install -y nodejs npm)" >&2
  exit 1
fi
if [[ ! -x "$root/.venv/bin/ema" ]]; then
  echo "frontend: $root/.venv/bin/ema is missing: set up the Python environment first (make setup)" >&2
  exit 1
fi

# npm ci when node_modules is absent or older than the lock file.
if [[ ! -d node_modules || package-lock.json -nt node_modules/.package-lock.json ]]; then
  step "npm ci"
  npm ci --no-audit --no-fund
fi

chromium="${CHROMIUM:-/usr/bin/chromium}"
if [[ ! -x "$chromium" ]]; then
  step "installing chromium (apt-get)"
  if [[ $(id -u) -ne 0 ]]; then
    echo "frontend: $chromium is missing; as root: apt-get update && apt-get install -y chromium" >&2
    exit 1
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq chromium >/dev/null
fi

step "build (tsc strict + vite)"
npm run --silent build

step "unit tests (vitest)"
npm run --silent test

step "end-to-end tests (chromium against ema serve)"
npm run --silent e2e

if [[ "${BENCH:-0}" == "1" ]]; then
  step "bench"
  npm run --silent bench
fi
