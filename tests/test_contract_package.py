"""The contract package needs pydantic and the standard library, nothing else (issue 11).

Oracle: the modules a fresh interpreter holds after importing every module of `contract`, each
checked against the standard library's own list (`sys.stdlib_module_names`). import-linter's
contract (``make lint``) checks the import statements; this checks what really gets loaded.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ALLOWED = {
    "contract",
    "pydantic",
    "pydantic_core",
    "typing_extensions",
    "annotated_types",
    "typing_inspection",
}

PROBE = """
import importlib, json, pkgutil, sys
import contract
for m in pkgutil.walk_packages(contract.__path__, "contract."):
    importlib.import_module(m.name)
print(json.dumps(sorted({name.split(".")[0] for name in sys.modules})))
"""


def test_importing_every_contract_module_loads_only_pydantic_and_the_standard_library() -> None:
    out = subprocess.run(
        [sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, check=True, timeout=60
    )
    loaded = set(json.loads(out.stdout))
    foreign = sorted(
        m for m in loaded - ALLOWED if m not in sys.stdlib_module_names and not m.startswith("_")
    )
    assert "contract" in loaded and "pydantic" in loaded
    assert foreign == [], f"contract pulls in {foreign}"
