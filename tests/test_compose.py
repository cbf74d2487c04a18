"""docker-compose.yml, checked statically (there is no Docker engine here): it parses, every
service's command is a real `ema` command with real options, and every EMA_* variable it sets is
a real setting."""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

import yaml

from backend.config import Settings
from ema.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
# Variables read outside backend.config.Settings, by the commands that use them.
OTHER_SETTINGS = {"EMA_API_KEY"}


def _compose() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    return data


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def test_compose_parses_with_the_three_services() -> None:
    services = _compose()["services"]
    assert set(services) == {"postgres", "backend", "gateway"}
    assert "pgdata" in _compose()["volumes"]
    assert any("pgdata:" in v for v in services["postgres"]["volumes"]), (
        "PostgreSQL keeps its data in a volume"
    )
    assert services["backend"]["healthcheck"]["test"], "the backend has a health check"


def test_every_command_exists_in_the_project() -> None:
    commands = _subparsers(build_parser())
    for name, service in _compose()["services"].items():
        cmd = service.get("command")
        if cmd is None:
            continue
        assert cmd[0] == "ema", name
        sub = commands.get(cmd[1])
        assert sub is not None, f"{name}: `ema {cmd[1]}` is not a command"
        known = {opt for action in sub._actions for opt in action.option_strings}
        for arg in cmd[2:]:
            if arg.startswith("--"):
                assert arg in known, f"{name}: `ema {cmd[1]}` has no option {arg}"
        sub.parse_args(cmd[2:])  # the values are valid too


def test_every_variable_is_a_real_setting() -> None:
    fields = {f"EMA_{name.upper()}" for name in Settings.model_fields}
    for name, service in _compose()["services"].items():
        for var in service.get("environment", {}):
            if var.startswith("EMA_"):
                assert var in fields | OTHER_SETTINGS, f"{name}: {var} is not a setting"


def test_dockerfile_copies_every_package() -> None:
    text = (ROOT / "Dockerfile").read_text()
    for package in ("actuator", "backend", "db", "ema", "gateway"):
        assert re.search(rf"^COPY {package}/ {package}/$", text, re.M), package
