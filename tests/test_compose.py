"""docker-compose.yml, checked statically (there is no Docker engine here): it parses, every
service's command is a real `ema` command with real options, and every EMA_* variable it sets is
a real setting."""

from __future__ import annotations

import argparse
import re
import tomllib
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
    assert set(services) == {"postgres", "backend", "gateway", "proxy"}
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
    found = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]
    packages = [pattern.rstrip("*") for pattern in found["include"]]
    assert "actuator" in packages and "gateway" in packages
    for package in packages:
        assert re.search(rf"^COPY {package}/ {package}/$", text, re.M), package


def test_clients_reach_the_backend_only_through_tls() -> None:
    services = _compose()["services"]
    assert "ports" not in services["backend"], "the backend's plain HTTP is not published"
    proxy = services["proxy"]
    assert "443:443" in proxy["ports"]
    mounts = {v.split(":")[1]: v.split(":")[0] for v in proxy["volumes"]}
    caddyfile = ROOT / mounts["/etc/caddy/Caddyfile"]
    assert caddyfile.is_file(), "the proxy's configuration is in the repository"
    text = caddyfile.read_text()
    assert re.search(r"^\s*reverse_proxy backend:8000$", text, re.M)
    assert re.search(r"^\s*tls \{\$TLS_MODE:internal\}$", text, re.M), (
        "TLS on, with a certificate or Caddy's CA"
    )
    port = services["backend"]["command"][services["backend"]["command"].index("--port") + 1]
    assert services["backend"]["expose"] == [port]
