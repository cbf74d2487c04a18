"""The ``ema`` command line: simulate perturbation tests and analyse them.

Errors a user can cause (a bad file, a bad option) are reported in one line on stderr with a
non-zero exit status, never as a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from actuator.identification.analysis import AnalysisResult
from actuator.identification.perturbation import PerturbationDesign, run_test
from actuator.identification.records import analyze_record, record_from_trajectory
from actuator.model.params import (
    PARAMETER_NAMES,
    PARAMETER_UNITS,
    REFERENCE,
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
    PhysicalParams,
)
from actuator.model.simulate import Quantisation, SensorNoise
from actuator.model.thermal import TEMPERATURE_RANGE_C, Thermal, at_temperature
from contract.atomic import write_json
from contract.record import RecordError
from ema.cli_args import UsageError, positive
from ema.records import load_record

__all__ = ["main"]


def _key_values(text: str, option: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"{option}: expected KEY=VALUE pairs separated by commas, got {item!r}")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise UsageError(f"{option}: {key.strip()} must be a number, got {value!r}") from None
    return out


def parse_set(text: str | None) -> PhysicalParams:
    """``R=1.1,D=3.6e-4`` -> the reference actuator with those absolute values [SI]."""
    if not text:
        return REFERENCE
    values = _key_values(text, "--set")
    unknown = sorted(set(values) - set(PARAMETER_NAMES))
    if unknown:
        raise UsageError(
            f"--set: unknown parameter(s) {', '.join(unknown)}; use {', '.join(PARAMETER_NAMES)}"
        )
    bad = [k for k, v in values.items() if not v > 0]
    if bad:
        raise UsageError(f"--set: {', '.join(bad)} must be positive")
    return REFERENCE.with_values(**values)


def at_test_temperature(params: PhysicalParams, temperature_c: float, thermal: str | None) -> PhysicalParams:
    """The 20 C parameters ``params`` at ``temperature_c`` [C] by the law of `actuator.model.thermal`."""
    lo, hi = TEMPERATURE_RANGE_C
    if not lo <= temperature_c <= hi:  # also refuses nan
        raise UsageError(f"--temperature-c must be from {lo:g} to {hi:g} C, got {temperature_c:g}")
    try:
        coeffs = Thermal.from_json(_key_values(thermal, "--thermal") if thermal else None)
    except (ValueError, TypeError) as exc:
        raise UsageError(f"--thermal: {exc}") from None
    return PhysicalParams(**at_temperature(params.as_dict(), temperature_c, coeffs))


def parse_noise(text: str | None) -> SensorNoise:
    """``i=0.05,w=1,x=1e-6`` (std per sensor), ``3x`` (3 times the reference) or ``0`` (none)."""
    if not text:
        return SensorNoise()
    text = text.strip()
    if text.endswith("x"):
        try:
            factor = float(text[:-1])
        except ValueError:
            raise UsageError(f"--noise: {text!r} is not a multiple like 3x") from None
        if not (factor >= 0 and np.isfinite(factor)):
            raise UsageError(f"--noise: the multiple must be a finite number >= 0, got {text!r}")
        return SensorNoise().scaled(factor)
    if text in ("0", "off", "none"):
        return SensorNoise(0.0, 0.0, 0.0)
    values = _key_values(text, "--noise")
    unknown = sorted(set(values) - {"i", "w", "x"})
    if unknown:
        raise UsageError(f"--noise: unknown sensor(s) {', '.join(unknown)}; use i, w, x")
    if any(v < 0 for v in values.values()):
        raise UsageError("--noise: standard deviations cannot be negative")
    ref = SensorNoise()
    return SensorNoise(values.get("i", ref.i), values.get("w", ref.w), values.get("x", ref.x))


MAX_SIMULATED_SAMPLES = 1_000_000
"""The longest test `ema simulate-test` writes [samples]."""


def cmd_simulate_test(args: argparse.Namespace) -> int:
    """Simulate one perturbation test and write its ``ema.test/1`` record."""
    for opt in ("duration", "rate", "amplitude", "bandwidth", "offset", "coulomb"):
        value = getattr(args, opt)
        if not np.isfinite(value):  # the record would carry NaN (not JSON), or never end
            raise UsageError(f"--{opt} must be a finite number, got {value}")
    if args.seed < 0:
        raise UsageError(f"--seed must be 0 or more, got {args.seed}")
    n_samples = round(args.duration * args.rate)
    if n_samples < 10:
        raise UsageError(
            f"a test needs at least 10 samples: --duration {args.duration:g} s at --rate {args.rate:g} Hz "
            f"gives {n_samples}"
        )
    if n_samples > MAX_SIMULATED_SAMPLES:
        # a record that size is hundreds of MB of JSON (the backend takes 32 MB): say so, not MemoryError
        raise UsageError(
            f"--duration {args.duration:g} s at --rate {args.rate:g} Hz gives {n_samples:,} samples; "
            f"at most {MAX_SIMULATED_SAMPLES:,} (the default test is 4 s at 1000 Hz)"
        )
    params = parse_set(args.set)
    if args.temperature_c is not None:
        params = at_test_temperature(params, args.temperature_c, args.thermal)
    noise = parse_noise(args.noise)
    known = _key_values(args.known, "--known") if args.known else None
    design = PerturbationDesign(args.signal, args.amplitude, args.bandwidth, args.offset)
    if not args.bandwidth < args.rate / 2:
        raise UsageError(
            f"--bandwidth {args.bandwidth:g} Hz must be below half the --rate ({args.rate / 2:g} Hz)"
        )
    traj = run_test(
        params,
        duration_s=args.duration,
        rate_hz=args.rate,
        seed=args.seed,
        design=design,
        noise=noise,
        quantisation=Quantisation() if args.quantise else None,
        coulomb_nm=args.coulomb,
    )
    record = record_from_trajectory(
        traj,
        args.rate,
        actuator_id=args.actuator_id,
        constants=REFERENCE_CONSTANTS,
        limits=REFERENCE_LIMITS,
        known=known,
        temperature_c=args.temperature_c,
    )
    if args.out is None:
        sys.stdout.write(json.dumps(record, separators=(",", ":")) + "\n")
    else:
        try:
            write_json(Path(args.out), record)
        except OSError as exc:
            raise UsageError(f"--out {args.out}: cannot write: {exc.strerror or exc}") from None
        print(
            f"wrote {args.out}: {args.duration:g} s at {args.rate:g} Hz, actuator {args.actuator_id}, "
            f"test_uid {record['test_uid']}",
            file=sys.stderr,
        )
    return 0


def _table(name: str, result: AnalysisResult) -> str:
    lines = [f"{name}: {'accepted' if result.accepted else 'REFUSED'}"]
    if result.fit_percent:
        f = result.fit_percent
        lines.append(
            f"  fit R_T^2: current {f['current']:.1f} %, speed {f['speed']:.1f} %, "
            f"overall {f['overall']:.1f} %"
            if "current" in f
            else f"  fit R_T^2: position {f['position']:.1f} % (a current-driven test)"
        )
    for reason in result.reasons:
        lines.append(f"  - {reason}")
    if result.accepted:
        lines.append(f"  {'param':<6}{'estimate':>14}{'std':>13}{'rel. std':>10}  unit")
        units = {**PARAMETER_UNITS, "coulomb_Nm": "N m", "offset_Nm": "N m"}
        for k in [p for p in (*PARAMETER_NAMES, "coulomb_Nm", "offset_Nm") if p in result.parameters]:
            v, s = result.parameters[k], result.std[k]
            rel = f"{100 * s / abs(v):>9.2f}%" if v else f"{'-':>10}"
            lines.append(f"  {k:<6}{v:>14.6g}{s:>13.3g}{rel}  {units[k]}")
    for k, why in result.not_identified.items():
        lines.append(f"  {k:<6}{'not identified':>14}: {why}")
    if result.referred is not None:
        ref = result.referred
        t, st = ref["temperature_c"], ref["temperature_std_k"]
        lines.append(f"  referred to 20 C from {t:g} C (+-{st:g} K):")
        for k in ("R", "Kt", "Ke"):
            v, s = ref["parameters"][k], ref["std"][k]
            lines.append(f"  {k:<6}{v:>14.6g}{s:>13.3g}{100 * s / v:>9.2f}%  {PARAMETER_UNITS[k]}")
    return "\n".join(lines)


def cmd_analyze(args: argparse.Namespace) -> int:
    """Analyse test records; with ``--json`` one result per line in input order."""
    if args.dbc and not args.can_log:
        raise UsageError("--dbc decodes a --can-log; give the log too")
    if args.dbc and args.profile == "cia402":
        raise UsageError("--dbc is the EMA protocol's; a --profile cia402 log is read with --eds")
    cia = [o for o in ("eds", "vendors", "drive_config") if getattr(args, o)]
    if cia and args.profile == "dbc":
        raise UsageError(f"--{cia[0].replace('_', '-')} reads CiA 402 logs: drop --profile dbc")
    if not args.files and not args.can_log:
        raise UsageError("give test record files, or --can-log F (a raw CAN log) with --dbc")
    status = 0
    for name in args.files:
        try:
            result = analyze_record(load_record(Path(name)))
        except RecordError as exc:
            status = 1
            print(f"ema analyze: {name}: {exc}", file=sys.stderr)
            if args.json:
                refused = AnalysisResult(reasons=[str(exc)]).to_json()
                print(json.dumps({"file": name, **refused, "error": str(exc)}))
            continue
        if args.json:
            print(json.dumps({"file": name, **result.to_json()}))
        else:
            print(_table(name, result))
        sys.stdout.flush()
    for name in args.can_log:
        status |= _analyze_can_log(name, args)
    return status


if TYPE_CHECKING:
    from gateway.can.canlog import LoggedTest


def _logged_tests(name: str, args: argparse.Namespace) -> list[LoggedTest]:
    """The tests of a CAN log, read with its profile (``auto``: the DBC's with ``--dbc``, else
    CiA 402 when it has SYNC and SDO).

    Raises ValueError (or the profile's own error) in one line."""
    from gateway.can.canlog import tests_from_log
    from gateway.can.protocol import DBC_PATH, Protocol
    from gateway.cia402.drive_config import load_drive_config
    from gateway.cia402.eds import load_eds
    from gateway.cia402.log_reader import is_cia402_log, read_frames, tests_from_cia402_log
    from gateway.cia402.vendors import load_vendors

    profile = "dbc" if args.profile == "auto" and args.dbc else args.profile  # a DBC given says it
    frames = None
    if profile == "auto":
        frames = read_frames(Path(name))
        profile = "cia402" if is_cia402_log(frames) else "dbc"
    if profile == "dbc":
        return tests_from_log(Path(name), Protocol.load(args.dbc or DBC_PATH))
    od = load_eds(args.eds)
    vendors, config = load_vendors(args.vendors), load_drive_config(args.drive_config)
    return tests_from_cia402_log(frames or read_frames(Path(name)), od, vendors, config)


def _analyze_can_log(name: str, args: argparse.Namespace) -> int:
    """Analyse every perturbation test in a raw CAN log (its profile's frames); 1 if any fails."""
    from actuator.identification.record_parser import parse_record
    from gateway.can.protocol import ProtocolError
    from gateway.cia402.drive_config import DriveConfigError
    from gateway.cia402.eds import EdsError
    from gateway.cia402.vendors import VendorTableError

    as_json = args.json
    try:
        found = _logged_tests(name, args)
    except (EdsError, VendorTableError, DriveConfigError) as exc:
        print(f"ema analyze: {exc}", file=sys.stderr)
        return 1
    except (ValueError, ProtocolError) as exc:
        print(f"ema analyze: {name}: {exc}", file=sys.stderr)
        return 1
    if not found:
        print(f"ema analyze: {name}: no perturbation test in this CAN log", file=sys.stderr)
        return 1
    status = 0
    for n, test in enumerate(found, 1):
        label = f"{name} test {n} ({test.actuator_id or f'node {test.node_id}'})"
        where = {"file": name, "test": n, "node_id": test.node_id, "actuator_id": test.actuator_id}
        if test.record is None:
            status = 1
            reason = test.failure or "incomplete test"
            print(f"ema analyze: {label}: {reason}", file=sys.stderr)
            if as_json:
                print(json.dumps({**where, **AnalysisResult(reasons=[reason]).to_json(), "error": reason}))
            continue
        record = parse_record(test.record)
        result = analyze_record(record)
        if as_json:
            print(json.dumps({**where, "test_uid": str(record.test_uid), **result.to_json()}))
        else:
            print(_table(label, result))
        sys.stdout.flush()
    return status


def cmd_demo(args: argparse.Namespace) -> int:
    """The whole product on simulated hardware (``--quick``: one test analysed, no services)."""
    if not args.quick:
        from ema.demo import run_demo

        return run_demo(args)
    from actuator.identification.analysis import analyze

    print("EMA fleet health demo: one perturbation test on the simulated reference actuator")
    print("  (4 s of band-limited noise on a 2 V offset, 1 kHz, reference sensor noise)\n")
    truth = REFERENCE.scaled(D=args.friction)
    traj = run_test(truth, seed=args.seed)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, supply_v=24.0, current_limit_a=10.0)
    print(_table("simulated test", result))
    if result.accepted:
        print(f"\n  {'param':<6}{'truth':>14}{'error':>10}{'error/std':>11}")
        for k in PARAMETER_NAMES:
            t = truth.as_dict()[k]
            err = result.parameters[k] - t
            print(f"  {k:<6}{t:>14.6g}{100 * err / t:>9.2f}%{err / result.std[k]:>11.2f}")
    return 0 if result.accepted else 1


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ema`` and its sub-commands."""
    parser = argparse.ArgumentParser(
        prog="ema",
        description="EMA fleet health: condition monitoring of electro-mechanical actuators.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    sim = sub.add_parser(
        "simulate-test",
        help="simulate a perturbation test and write its ema.test/1 record",
        description="Simulate one perturbation test on the reference actuator (or a variant) "
        "and write its ema.test/1 record (JSON).",
    )
    sim.add_argument("--out", metavar="F", help="output file (default: standard output)")
    sim.add_argument("--seed", type=int, default=0, help="seed of excitation and noise (default 0)")
    sim.add_argument("--duration", type=positive(float), default=4.0, metavar="S", help="seconds (default 4)")
    sim.add_argument(
        "--rate", type=positive(float), default=1000.0, metavar="HZ", help="sample rate (default 1000)"
    )
    sim.add_argument(
        "--set",
        metavar="K=V,..",
        help="true parameters that differ from the reference, SI units: R=1.1,D=3.6e-4",
    )
    sim.add_argument(
        "--noise", metavar="SPEC", help="sensor noise std: i=0.05,w=1,x=1e-6 (the default), 3x, or 0"
    )
    sim.add_argument("--coulomb", type=float, default=0.0, metavar="NM", help="Coulomb friction torque [N m]")
    sim.add_argument("--quantise", action="store_true", help="round the sensors to 12-bit ADC steps")
    sim.add_argument("--signal", choices=("noise", "prbs"), default="noise", help="perturbation signal")
    sim.add_argument(
        "--amplitude", type=positive(float), default=2.0, metavar="V", help="RMS [V] (default 2)"
    )
    sim.add_argument("--bandwidth", type=positive(float), default=100.0, metavar="HZ", help="default 100")
    sim.add_argument(
        "--offset", type=float, default=2.0, metavar="V", help="DC offset [V] (default 2; 0 = zero mean)"
    )
    sim.add_argument("--actuator-id", default="EMA-0001", help="actuator id in the record")
    sim.add_argument("--known", metavar="K=V", help="known constants for the record, e.g. Ke=0.05")
    sim.add_argument(
        "--temperature-c",
        type=float,
        metavar="T",
        help="winding temperature [C], -60 to 200: the --set values are at 20 C and R, Kt, Ke follow "
        "the temperature law; the record carries temperature_c (default: no temperature)",
    )
    sim.add_argument(
        "--thermal",
        metavar="K=V",
        help="temperature coefficients [1/K] for --temperature-c, default alpha_R=0.00393,beta_K=-0.0012",
    )
    sim.set_defaults(func=cmd_simulate_test)

    ana = sub.add_parser(
        "analyze",
        help="estimate R, L, D, J, Kt, Ke from test records",
        description="Estimate the six physical parameters (with standard deviations and R_T^2 fit) "
        "from ema.test/1 records. Exit status 1 if any file could not be read.",
    )
    ana.add_argument("files", nargs="*", metavar="F", help="test record files (JSON)")
    ana.add_argument("--json", action="store_true", help="one JSON result per line, in input order")
    ana.add_argument(
        "--can-log",
        action="append",
        default=[],
        metavar="F",
        help="a raw CAN log (.blf, .asc, ...) of perturbation tests: every test in it is analysed",
    )
    ana.add_argument("--dbc", metavar="F", help="the protocol for --can-log (default: gateway/ema.dbc)")
    ana.add_argument(
        "--profile",
        choices=("auto", "dbc", "cia402"),
        default="auto",
        help="the protocol of the --can-log: dbc (the EMA protocol), cia402 (CANopen drives, as "
        "ema gateway --profile cia402 --save-can writes them), or auto (default: dbc with --dbc, "
        "else cia402 when the log has SYNC and SDO frames)",
    )
    ana.add_argument(
        "--eds", metavar="F", help="cia402 logs: the drives' EDS (default gateway/ema-drive.eds)"
    )
    ana.add_argument(
        "--vendors", metavar="F", help="cia402 logs: the vendor table (default gateway/cia402/vendors.toml)"
    )
    ana.add_argument(
        "--drive-config", metavar="F", help="cia402 logs: the per-actuator config file the gateway used"
    )
    ana.set_defaults(func=cmd_analyze)

    demo = sub.add_parser(
        "demo",
        help="run the whole product on simulated actuators (backend, gateway, dashboard)",
        description="Start the backend (SQLite under --data-dir, reads open), seed months of daily tests "
        "of twelve simulated actuators with different health stories, and run the gateway with them "
        "on a virtual CAN bus, testing every few seconds. Prints the dashboard URL; Ctrl-C stops it all. "
        "--quick instead simulates and analyses one test and prints the six parameters.",
    )
    demo.add_argument("--quick", action="store_true", help="one test, analysed and compared with the truth")
    demo.add_argument("--seed", type=int, default=1)
    demo.add_argument(
        "--friction", type=positive(float), default=1.0, help="--quick: true D as a multiple of nominal"
    )
    demo.add_argument("--data-dir", default="data/demo", help="where the demo keeps its database and logs")
    demo.add_argument("--keep", action="store_true", help="keep the data of a previous run")
    demo.add_argument("--port", type=int, default=8000, help="backend port (a free one if taken)")
    demo.add_argument("--days", type=positive(int), default=30, help="days of history to seed (default 30)")
    demo.add_argument(
        "--test-every",
        type=positive(float),
        default=30.0,
        metavar="S",
        help="seconds between live tests of each actuator (default 30: the closed-loop actuators "
        "are handed over for each test, so faster leaves their loops little time)",
    )
    demo.add_argument(
        "--run-for", type=positive(float), default=None, metavar="S", help="stop after S seconds"
    )
    demo.set_defaults(func=cmd_demo)
    # Commands of the other parts of the product register themselves (imported here, not at the
    # top, so that `ema analyze` does not pay for importing a web framework).
    from ema import cli_control, cli_gateway, cli_loop, cli_reanalyze, cli_service

    cli_loop.register(sub)
    cli_control.register(sub)
    cli_service.register(sub)
    cli_gateway.register(sub)
    cli_reanalyze.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ema`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except UsageError as exc:
        parser.exit(2, f"ema {args.command}: {exc}\n")
    except BrokenPipeError:
        return 0
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
