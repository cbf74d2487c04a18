"""``ema identify-loop``: closed-loop identification of ``ema.loop/1`` records (paper, section 4.1).

The conventions of ``ema analyze``: with ``--json`` one JSON object per input, one per line, in
input order, each with a ``"file"`` key; otherwise a readable table. A file that cannot be read
gets a one-line error naming it on stderr (and, with ``--json``, a refused line with ``"error"``),
the others are still processed, and the exit status is 1. A record that cannot support an
estimate is *refused* with reasons: an answer, exit status 0.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from actuator.identification import LOAD_PARAMETER_NAMES, LOAD_PARAMETER_UNITS, LoopIdResult
from actuator.identification.records import identify_record
from actuator.model.params import REFERENCE, REFERENCE_CONSTANTS, Constants, PhysicalParams
from contract.atomic import write_json
from contract.loop_record import LoopRecord, LoopRecordError, load_loop_record, parse_loop_record
from ema.cli_args import UsageError
from ema.emps import record_from_emps

__all__ = ["load_loop_params", "register"]


def register(sub: Any) -> None:
    """Add ``identify-loop`` to the ``ema`` parser (``sub`` from ``add_subparsers``)."""
    p = sub.add_parser(
        "identify-loop",
        help="identify mass, friction and offset at the load from closed-loop records (ema.loop/1)",
        description="Estimate mass_kg, viscous_Ns_per_m, coulomb_N and offset_N (with standard "
        "deviations and the R_T^2 fit of the simulated position) from ema.loop/1 records of a "
        "closed-loop experiment: demand and position only. Exit status 1 if any file could not be read.",
    )
    p.add_argument("files", nargs="*", metavar="FILE", help="ema.loop/1 record files (JSON)")
    p.add_argument("--json", action="store_true", help="one JSON result per line, in input order")
    p.add_argument(
        "--from-emps",
        action="append",
        default=[],
        metavar="MAT",
        help="the EMPS benchmark's DATA_EMPS.mat (demand vir, force_per_unit gtau, x qm, x_ref qg): "
        "converted to ema.loop/1 and identified",
    )
    p.add_argument("--out", metavar="F", help="with one --from-emps: also write the converted record here")
    p.set_defaults(func=cmd_identify_loop)


def _table(name: str, result: LoopIdResult) -> str:
    lines = [f"{name}: {'accepted' if result.accepted else 'REFUSED'}"]
    if result.fit_percent:
        lines.append(f"  fit R_T^2 of the simulated position: {result.fit_percent['position']:.2f} %")
    for reason in result.reasons:
        lines.append(f"  - {reason}")
    if result.accepted:
        lines.append(f"  {'param':<18}{'estimate':>14}{'std':>12}{'rel. std':>10}  unit")
        for k in LOAD_PARAMETER_NAMES:
            v, s = result.parameters[k], result.std[k]
            rel = f"{100 * s / abs(v):>9.2f}%" if v != 0 else f"{'-':>10}"
            lines.append(f"  {k:<18}{v:>14.6g}{s:>12.3g}{rel}  {LOAD_PARAMETER_UNITS[k]}")
        method = result.diagnostics.get("std_method")
        if method:
            lines.append(f"  (std: {method})")
    return "\n".join(lines)


def _emit(name: str, result: LoopIdResult, as_json: bool, extra: dict[str, Any] | None = None) -> None:
    if as_json:
        print(json.dumps({"file": name, **(extra or {}), **result.to_json()}))
    else:
        print(_table(name, result))
    sys.stdout.flush()


def _fail(name: str, message: str, as_json: bool) -> None:
    print(f"ema identify-loop: {name}: {message}", file=sys.stderr)
    if as_json:
        print(json.dumps({"file": name, **LoopIdResult(reasons=[message]).to_json(), "error": message}))
        sys.stdout.flush()


def cmd_identify_loop(args: argparse.Namespace) -> int:
    """Identify each record; with ``--json`` one result per line in input order."""
    if not args.files and not args.from_emps:
        raise UsageError("give ema.loop/1 record files, or --from-emps DATA_EMPS.mat")
    if args.out and len(args.from_emps) != 1:
        raise UsageError("--out writes the record converted from one --from-emps file; give exactly one")
    status = 0
    for name in args.files:
        try:
            record = load_loop_record(Path(name))
        except LoopRecordError as exc:
            status = 1
            _fail(name, str(exc), args.json)
            continue
        _emit(name, identify_record(record), args.json, {"test_uid": str(record.test_uid)})
    for name in args.from_emps:
        try:
            data = record_from_emps(Path(name))
            record = parse_loop_record(data)
        except LoopRecordError as exc:
            status = 1
            _fail(name, str(exc), args.json)
            continue
        if args.out:
            try:
                write_json(Path(args.out), data)
            except OSError as exc:
                raise UsageError(f"--out {args.out}: cannot write: {exc.strerror or exc}") from None
            print(f"wrote {args.out}: ema.loop/1, test_uid {data['test_uid']}", file=sys.stderr)
        _emit(name, identify_record(record), args.json, {"test_uid": str(record.test_uid)})
    return status


def load_loop_params(name: str) -> tuple[PhysicalParams, Constants, LoopIdResult]:
    """The PIP design model from an ``ema.loop/1`` record: identified, then back at the motor.

    The load model ``M v' + Fv v = force_per_unit I`` is the design model's
    ``J w' + D w = Kt I`` with ``w = r v``, ``r = 2 pi N / lead``: ``J = M / r^2``, ``D = Fv / r^2``,
    ``Kt = force_per_unit / r``. N and the lead come from the record's axis (or the reference
    actuator's); R, L and Ke do not enter the PIP design and stay the reference's.

    Raises
    ------
    UsageError
        If the file cannot be read or the identification refuses it (with the reasons).
    """
    try:
        record: LoopRecord = load_loop_record(Path(name))
    except LoopRecordError as exc:
        raise UsageError(f"--from-loop {name}: {exc}") from None
    result = identify_record(record)
    if not result.accepted:
        raise UsageError(f"--from-loop {name}: the identification was refused: {'; '.join(result.reasons)}")
    axis = record.axis
    constants = Constants(
        REFERENCE_CONSTANTS.amplifier_gain,
        axis.gear_ratio or REFERENCE_CONSTANTS.gear_ratio,
        axis.screw_lead_m or REFERENCE_CONSTANTS.screw_lead_m,
    )
    r = 2.0 * math.pi * constants.gear_ratio / constants.screw_lead_m
    p = result.parameters
    params = REFERENCE.with_values(
        J=p["mass_kg"] / r**2, D=p["viscous_Ns_per_m"] / r**2, Kt=axis.force_per_unit / r
    )
    return params, constants, result
