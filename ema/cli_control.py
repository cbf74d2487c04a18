"""Sub-commands of ``ema`` for the control commands: design-pip, scenario.

``ema design-pip`` prints the PIP gains designed by pole placement, the closed-loop poles and the
predicted overshoot and 2 % settling time. ``ema scenario F.toml --out run.csv [--rrd run.rrd]``
runs a closed-loop scenario in simulated time and writes the scenario CSV (docs/control.md) (and a Rerun
recording). Errors a user can cause (a bad file, an unknown key, a bad value) are one line on
stderr with exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import cmath
import io
import json
import math
import sys
import time
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from actuator.control import CSV_COLUMNS, ScenarioError, ScenarioResult, parse_scenario, run_scenario
from actuator.control.pip import PipDesign, design_pip
from actuator.model.params import (
    PARAMETER_NAMES,
    PARAMETER_UNITS,
    REFERENCE,
    REFERENCE_CONSTANTS,
    PhysicalParams,
)
from contract.atomic import write_atomic
from ema.cli_args import UsageError, positive

__all__ = ["load_params", "register", "write_csv"]

_FLAG_COLUMNS = {"fault_current", "fault_velocity", "fault_position"}
_LONG_RUN_STEPS = 20000  # runs at least this long print their progress


def register(sub: Any) -> None:
    """Add this module's sub-commands to the ``ema`` parser (``sub`` from ``add_subparsers``)."""
    pip = sub.add_parser(
        "design-pip",
        help="design PIP position-control gains by pole placement",
        description="Design the PIP gains from the common model (the reference actuator, or the "
        "parameters given) and print them with the closed-loop poles and the predicted step response.",
    )
    pip.add_argument("--wn-hz", type=positive(float), default=2.0, metavar="HZ", help="natural frequency (2)")
    pip.add_argument("--zeta", type=positive(float), default=0.5, help="damping ratio (0.5)")
    pip.add_argument(
        "--third-pole-factor",
        type=positive(float),
        default=10.0,
        metavar="F",
        help="third pole at -F wn (10)",
    )
    pip.add_argument("--rate", type=positive(float), default=1000.0, metavar="HZ", help="sample rate (1000)")
    pip.add_argument(
        "--params",
        metavar="JSON",
        help="parameters that differ from the reference, SI units: a JSON object such as "
        "'{\"D\": 3.6e-4}', or a file with one (an `ema analyze --json` result will do)",
    )
    pip.add_argument(
        "--from-loop",
        metavar="FILE",
        help="design from the model identified in closed loop from an ema.loop/1 record "
        "(mass and viscous friction at the load, with the axis constants)",
    )
    pip.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    pip.set_defaults(func=cmd_design_pip)

    sc = sub.add_parser(
        "scenario",
        help="run a closed-loop scenario and write its CSV",
        description="Run a closed-loop scenario (TOML, see docs/control.md) in simulated time with the "
        "loop the gateway runs, and write one CSV row per control step.",
    )
    sc.add_argument("file", metavar="F.toml", help="scenario file")
    sc.add_argument("--out", required=True, metavar="run.csv", help="CSV output file")
    sc.add_argument("--rrd", metavar="run.rrd", help="also record the run for the Rerun viewer")
    sc.set_defaults(func=cmd_scenario)


# --- design-pip ----------------------------------------------------------------------------------


def load_params(text: str | None) -> PhysicalParams:
    """The reference actuator with the values of a JSON object (text or file) [SI].

    Accepts ``{"D": 3.6e-4, ...}`` or an analysis result ``{"parameters": {...}, "accepted": ...}``.

    Raises
    ------
    UsageError
        Naming the key or the problem.
    """
    if not text:
        return REFERENCE
    path = Path(text)
    source = "--params"
    if not text.lstrip().startswith("{") and path.is_file():
        source = f"--params {text}"
        text = path.read_text(encoding="utf-8")
    data = _json_object(text, source)
    if isinstance(data, dict) and "parameters" in data:
        if data.get("accepted") is False:
            raise UsageError(f"{source}: the analysis was refused: {'; '.join(data.get('reasons', []))}")
        data = data["parameters"]
    if not isinstance(data, dict):
        raise UsageError(f'{source}: expected a JSON object like {{"D": 3.6e-4}}')
    unknown = sorted(set(data) - set(PARAMETER_NAMES))
    if unknown:
        raise UsageError(
            f"{source}: unknown parameter(s) {', '.join(unknown)}; use {', '.join(PARAMETER_NAMES)}"
        )
    bad = [k for k, v in data.items() if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0]
    if bad:
        raise UsageError(f"{source}: {', '.join(bad)} must be positive numbers (SI units)")
    return REFERENCE.with_values(**{k: float(v) for k, v in data.items()})


def _json_object(text: str, source: str) -> Any:
    """A JSON document, or the first line of JSON Lines (what `ema analyze --json` prints)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        first = text.strip().splitlines()[0] if text.strip() else ""
        try:
            return json.loads(first)
        except json.JSONDecodeError:
            raise UsageError(
                f"{source}: not a JSON object ({exc.msg} at line {exc.lineno} column {exc.colno})"
            ) from None


def _s_plane(z: complex, dt: float) -> tuple[float, float]:
    """Natural frequency [Hz] and damping ratio of a z-plane pole, from ``s = ln(z) / dt``."""
    s = cmath.log(z) / dt
    wn = abs(s)
    return wn / (2 * math.pi), -s.real / wn


def _design_json(params: PhysicalParams, d: PipDesign) -> dict[str, Any]:
    poles = d.closed_loop_poles()
    return {
        "parameters": params.as_dict(),
        "spec": {"wn_hz": d.wn_hz, "zeta": d.zeta, "third_pole_factor": d.third_pole_factor, "dt": d.dt},
        "gains": {"k_w": d.k_w, "k_x": d.k_x, "k_i": d.k_i},
        "poles": [{"re": p.real, "im": p.imag} for p in poles],
        "overshoot_percent": d.overshoot_percent,
        "settling_s": d.settling_s,
        "current_limit_a": d.current_limit_a,
    }


def _design_table(params: PhysicalParams, d: PipDesign) -> str:
    lines = ["PIP design by pole placement on the common model (eq. 3 + integral of position error)"]
    lines.append(
        "  model: " + ", ".join(f"{k}={v:.4g} {PARAMETER_UNITS[k]}" for k, v in params.as_dict().items())
    )
    lines.append(
        f"  spec:  wn = {d.wn_hz:g} Hz, zeta = {d.zeta:g}, third pole at -{d.third_pole_factor:g} wn, "
        f"T = {d.dt * 1e3:g} ms"
    )
    lines.append("  gains: I(k) = -k_w w(k) - k_x x(k) + k_i z(k),  z(k) = z(k-1) + x_d(k) - x(k)")
    lines.append(f"    k_w = {d.k_w:.6g} A per rad/s")
    lines.append(f"    k_x = {d.k_x:.6g} A/m")
    lines.append(f"    k_i = {d.k_i:.6g} A/m per sample")
    lines.append("  closed-loop poles (z, and as s = ln(z)/T):")
    for p in d.closed_loop_poles():
        f, zeta = _s_plane(complex(p), d.dt)
        lines.append(
            f"    {p.real:+.6f} {p.imag:+.6f}j   |z| = {abs(p):.6f}   wn = {f:.4g} Hz, zeta = {zeta:.3g}"
        )
    lines.append(
        f"  predicted step response: overshoot {d.overshoot_percent:.2f} %, 2 % settling {d.settling_s:.3f} s"
    )
    lines.append(f"  (demand limited to +/-{d.current_limit_a:g} A; incremental form, no wind-up)")
    return "\n".join(lines)


def cmd_design_pip(args: argparse.Namespace) -> int:
    """Print the PIP design for a specification."""
    constants = REFERENCE_CONSTANTS
    if args.from_loop:
        if args.params:
            raise UsageError("give --params or --from-loop, not both")
        from ema.cli_loop import load_loop_params

        params, constants, _ = load_loop_params(args.from_loop)
    else:
        params = load_params(args.params)
    if not args.wn_hz < args.rate / 20:
        raise UsageError(
            f"--wn-hz {args.wn_hz:g} must be below a twentieth of --rate ({args.rate / 20:g} Hz)"
        )
    try:
        d = design_pip(
            params,
            dt=1.0 / args.rate,
            wn_hz=args.wn_hz,
            zeta=args.zeta,
            third_pole_factor=args.third_pole_factor,
            constants=constants,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(json.dumps(_design_json(params, d)) if args.json else _design_table(params, d))
    return 0


# --- scenario ------------------------------------------------------------------------------------


def _read_scenario(name: str) -> dict[str, Any]:
    path = Path(name)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UsageError(f"{name}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{name}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{name}: not valid TOML: {exc}") from None


def write_csv(stream: TextIO, columns: Mapping[str, np.ndarray]) -> None:
    """Write the scenario CSV (docs/control.md): a header, then one row per control step (flags as 0/1)."""
    stream.write(",".join(CSV_COLUMNS) + "\n")
    formats = ["%d" if k in _FLAG_COLUMNS else "%.10g" for k in CSV_COLUMNS]
    table = np.column_stack([columns[k] for k in CSV_COLUMNS])
    np.savetxt(stream, table, fmt=formats, delimiter=",")


def _progress(total_s: float, stream: TextIO) -> Callable[[float], None]:
    tty = stream.isatty()
    step = 1 if tty else 10  # a terminal line updates in place; a log gets one line per 10 %
    shown = [0]

    def report(fraction: float) -> None:
        percent = int(100 * fraction + 1e-9)
        if percent // step <= shown[0] // step:
            return
        shown[0] = percent
        text = f"  {percent:3d} %  ({fraction * total_s:.1f} of {total_s:g} s simulated)"
        stream.write(("\r" + text) if tty else (text + "\n"))
        if tty and percent >= 100:
            stream.write("\n")
        stream.flush()

    return report


def _summary(name: str, out: str, result: ScenarioResult, duration_s: float) -> str:
    c = result.columns
    parts = [f"wrote {out}: {c['t'].size} rows ({duration_s:g} s simulated)"]
    raised = []
    for key in ("fault_current", "fault_velocity", "fault_position"):
        on = np.flatnonzero(c[key] > 0.5)
        if on.size:
            raised.append(f"{key.removeprefix('fault_')} {c['t'][on[0]]:.3f}-{c['t'][on[-1]]:.3f} s")
    parts.append("flags: " + (", ".join(raised) if raised else "none"))
    error = c["x_true"] - c["x_demand"]
    parts.append(f"tracking RMS {1e6 * math.sqrt(float(np.mean(error**2))):.1f} um")
    if result.identification is not None:
        est = result.identification.parameters
        parts.append("designed from the estimate " + ", ".join(f"{k}={est[k]:.4g}" for k in ("D", "J", "Kt")))
    return f"{name}: " + "; ".join(parts)


def cmd_scenario(args: argparse.Namespace) -> int:
    """Run a scenario file and write its CSV (and .rrd)."""
    try:
        scenario = parse_scenario(_read_scenario(args.file))
    except ScenarioError as exc:
        raise UsageError(f"{args.file}: {exc}") from None
    if args.rrd and not args.rrd.endswith(".rrd"):
        raise UsageError(f"--rrd {args.rrd}: the file name must end in .rrd")
    steps = round(scenario.duration_s * scenario.rate_hz)
    progress = _progress(scenario.duration_s, sys.stderr) if steps >= _LONG_RUN_STEPS else None
    try:
        result = run_scenario(scenario, progress=progress, clock=time.perf_counter if args.rrd else None)
    except ScenarioError as exc:
        raise UsageError(f"{args.file}: {exc}") from None
    try:
        buffer = io.StringIO(newline="")
        write_csv(buffer, result.columns)
        write_atomic(Path(args.out), buffer.getvalue())  # all rows or the old file, never a part
    except OSError as exc:
        raise UsageError(f"--out {args.out}: cannot write: {exc.strerror or exc}") from None
    if args.rrd:
        _write_rrd(args.rrd, args.file, result)
    print(_summary(args.file, args.out, result, scenario.duration_s), file=sys.stderr)
    return 0


def _write_rrd(name: str, scenario: str, result: ScenarioResult) -> None:
    from live_view.view import RerunView  # Rerun is imported only when a recording is asked for

    try:
        with RerunView(f"save:{name}", ["scenario"], application_id="ema_scenario") as view:
            view.log_columns("scenario", result.columns, result.step_seconds)
            view.event("scenario", 0.0, f"scenario {scenario}")
    except OSError as exc:
        raise UsageError(f"--rrd {name}: cannot write: {exc.strerror or exc}") from None
