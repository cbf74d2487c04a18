#!/usr/bin/env bash
# Regenerate the typed API client from the backend's OpenAPI document.
#
#   frontend/scripts/generate-client.sh          write src/api/openapi.json and src/api/schema.d.ts
#   frontend/scripts/generate-client.sh --check  exit 1 if the checked-in client is not current
#
# The spec comes from the Python app itself (no server needed); the types from openapi-typescript;
# src/api/client.ts is the thin hand-written fetch wrapper over openapi-fetch that uses them.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
root="$(cd "$here/.." && pwd)"
py="${EMA_PYTHON:-$root/.venv/bin/python}"
out="$here/src/api"
check=0
[[ "${1:-}" == "--check" ]] && check=1

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
(cd "$root" && "$py" -c "from backend.app import create_app; from backend.config import Settings; import json; print(json.dumps(create_app(Settings(database_url='sqlite://')).openapi(), indent=2, sort_keys=True))") > "$tmp/openapi.json"
(cd "$here" && node scripts/openapi-types.mjs "$tmp/openapi.json" "$tmp/schema.d.ts")

if (( check )); then
  status=0
  for f in openapi.json schema.d.ts; do
    if ! cmp -s "$tmp/$f" "$out/$f"; then
      echo "frontend/src/api/$f is not current: run frontend/scripts/generate-client.sh" >&2
      status=1
    fi
  done
  exit $status
fi
cp "$tmp/openapi.json" "$tmp/schema.d.ts" "$out/"
echo "wrote $out/openapi.json and $out/schema.d.ts" >&2
