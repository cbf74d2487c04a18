"""Benchmark of the position loop: speed of one control step, detection delays, false flags,
accommodation and step response against the design (issue 6's targets).

Run: ``.venv/bin/python bench/control.py [--seeds 10] [--seconds 600] [--workers 2]``. Prints
tables; with ``--json F`` also writes the figures. Everything but the timings is seeded and in
simulated time; the timings are wall-clock on this machine, single-threaded BLAS.

1. Per-step compute time of `actuator.control.loop.ControlStep.step` (observer bank + PIP), measured
   inside closed-loop runs: median, 99th percentile, max [us]; target <= 50 us.
2. A 1 kHz wall-clock schedule of four such loops in one thread (no CAN): lateness of each period
   behind its deadline and the share of missed deadlines, an indication for the gateway.
3. Detection delay of every fault kind on every sensor, at rest and moving, counted from the
   moment the fault is observable (the faulty reading first differs from the truth by more than
   five noise standard deviations), and whether the flagged sensor is the faulty one.
4. False flags over ``--seconds`` of fault-free operation for ``--seeds`` seeds, the plant off by
   up to 10 % in every parameter, Coulomb friction at 2 % of the rated torque, reference noise.
5. Accommodation: tracking RMS ratios of the paper's Figs. 6-8 scenarios.
6. Step response (overshoot, 2 % settling) against the design: matched, saturating, D and J +30 %
   with nominal and identified designs.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tomllib  # noqa: E402
from multiprocessing import Pool  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actuator.control import parse_scenario, run_scenario  # noqa: E402
from actuator.control.loop import ControlStep, design_loop  # noqa: E402
from actuator.control.pip import step_metrics  # noqa: E402
from actuator.model.drive import Drive, SensorFault  # noqa: E402
from actuator.model.params import PARAMETER_NAMES, REFERENCE  # noqa: E402
from actuator.model.simulate import SensorNoise  # noqa: E402

SCENARIOS = Path(__file__).resolve().parents[1] / "docs" / "scenarios"
NOISE = SensorNoise()
STD = {"current": NOISE.i, "velocity": NOISE.w, "position": NOISE.x}
TRUE = {"current": "i_true", "velocity": "w_true", "position": "x_true"}
MEAS = {"current": "i_meas", "velocity": "w_meas", "position": "x_meas"}
FLAG = {"current": "fault_current", "velocity": "fault_velocity", "position": "fault_position"}
STEPS = {"kind": "steps", "amplitude_m": 0.001, "period_s": 4.0}
COULOMB_NM = 0.02 * REFERENCE.Kt * 10.0  # 2 % of the rated torque Kt * 10 A


def _run(**kw: Any) -> dict[str, np.ndarray]:
    return run_scenario(parse_scenario({"duration_s": 10.0, "setpoint": STEPS} | kw)).columns


def _load(name: str, **changes: Any) -> Any:
    return parse_scenario(tomllib.loads((SCENARIOS / name).read_text()) | changes)


def _rms(c: dict[str, np.ndarray], t0: float = 0.0, t1: float = math.inf) -> float:
    on = (c["t"] >= t0) & (c["t"] < t1)
    return float(np.sqrt(np.mean((c["x_true"][on] - c["x_demand"][on]) ** 2)))


def _row(cells: list[str], widths: list[int]) -> str:
    return "".join(
        f"{c:>{w}}" if i else f"{c:<{w}}" for i, (c, w) in enumerate(zip(cells, widths, strict=True))
    )


# --- 1, 2: speed ------------------------------------------------------------------------------------


def step_timing(steps: int) -> dict[str, float]:
    """Compute time of ControlStep.step inside a closed loop with faults coming and going."""
    faults = [SensorFault("velocity", "loss", 2.8, 7.4), SensorFault("current", "loss", 12.0, 15.0)]
    drive = Drive(REFERENCE, noise=NOISE, faults=faults, seed=1)
    loop = ControlStep(design_loop(REFERENCE))
    clock = time.perf_counter_ns
    times = np.empty(steps)
    for k in range(steps):
        r = drive.read()
        x_d = 0.001 if (r.t % 4.0) < 2.0 else 0.0
        t0 = clock()
        out = loop.step(r.i, r.w, r.x, x_d)
        times[k] = clock() - t0
        drive.step(out.i_demand)
    us = times / 1e3
    result = {
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
    }
    print("\n1. Per-step compute time of the observer bank + PIP (one actuator), target <= 50 us")
    print(
        f"   {steps} steps: median {result['median_us']:.1f} us, p99 {result['p99_us']:.1f} us, "
        f"max {us.max():.0f} us"
    )
    return result


def schedule(actuators: int, seconds: float) -> dict[str, float]:
    """Four loops (each with its simulated drive) on a 1 kHz wall-clock schedule in one thread."""
    period = 1e-3
    drives = [Drive(REFERENCE, noise=NOISE, seed=s) for s in range(actuators)]
    loops = [ControlStep(design_loop(REFERENCE)) for _ in range(actuators)]
    n = round(seconds / period)
    lateness = np.empty(n)
    start = time.perf_counter()
    for k in range(n):
        deadline = start + (k + 1) * period
        for drive, loop in zip(drives, loops, strict=True):
            r = drive.read()
            out = loop.step(r.i, r.w, r.x, 0.001 if (r.t % 4.0) < 2.0 else 0.0)
            drive.step(out.i_demand)
        done = time.perf_counter()
        lateness[k] = done - deadline
        while time.perf_counter() < deadline:
            pass  # busy-wait to the next period: sleeping is far coarser than 1 ms
    late = np.maximum(lateness, 0.0) * 1e6
    missed = float(np.mean(lateness > 0.0) * 100)
    result = {
        "missed_percent": missed,
        "lateness_p50_us": float(np.percentile(late, 50)),
        "lateness_p99_us": float(np.percentile(late, 99)),
        "lateness_max_us": float(late.max()),
        "busy_percent": float(np.mean(lateness + period) / period * 100) if n else 0.0,
    }
    print(f"\n2. {actuators} loops + simulated drives on a 1 kHz wall-clock schedule ({seconds:g} s, no CAN)")
    print(
        f"   missed deadlines {missed:.2f} %; lateness p50 {result['lateness_p50_us']:.0f} us, "
        f"p99 {result['lateness_p99_us']:.0f} us, max {result['lateness_max_us']:.0f} us"
    )
    return result


# --- 3: detection -----------------------------------------------------------------------------------

KINDS = ("loss", "stuck", "bias", "drift", "noise", "gain")
STARTS = {"at rest at 1 mm": 1.5, "moving": 2.02, "at rest at 0": 3.5}


def _magnitude(kind: str, sensor: str, ranges: dict[str, float]) -> float:
    if kind in ("bias", "drift"):
        return 0.05 * ranges[sensor]  # 5 % of the range (per second for a drift)
    if kind == "noise":
        return 5.0 * STD[sensor]
    return {"loss": 0.0, "stuck": 0.0, "gain": 0.5}[kind]


def _detect(args: tuple[str, str, float, float]) -> dict[str, Any]:
    sensor, kind, start, magnitude = args
    fault = {"sensor": sensor, "kind": kind, "start_s": start, "magnitude": magnitude}
    c = _run(duration_s=start + 2.5, fault=[fault])
    after = c["t"] >= start
    obs = np.flatnonzero(after & (np.abs(c[MEAS[sensor]] - c[TRUE[sensor]]) > 5 * STD[sensor]))
    det = np.flatnonzero(after & (c[FLAG[sensor]] > 0.5))
    uni = np.flatnonzero(after & (c["unisolated"] > 0.5))
    t_obs = float(c["t"][obs[0]]) if obs.size else None
    t_det = float(c["t"][det[0]]) if det.size else None
    return {
        "sensor": sensor,
        "kind": kind,
        "start_s": start,
        "observable_s": t_obs,
        "flagged_s": t_det,
        "delay_ms": None if (t_obs is None or t_det is None) else 1e3 * (t_det - t_obs),
        "wrong_flags": [s for s in FLAG if s != sensor and c[FLAG[s]].any()],
        "unisolated_s": float(c["t"][uni[0]]) if uni.size else None,
    }


def detection(pool: Any) -> list[dict[str, Any]]:
    c = _run(duration_s=4.0)
    ranges = {s: float(c[TRUE[s]].max() - c[TRUE[s]].min()) for s in TRUE}
    jobs = [(s, k, t, _magnitude(k, s, ranges)) for s in FLAG for k in KINDS for t in STARTS.values()]
    rows = pool.map(_detect, jobs)
    print("\n3. Detection delay [ms] from observability (5 noise std), 1 mm steps, reference plant")
    print(
        "   faults: bias and drift 5 % of the signal's range (drift per second), noise 5 std, gain 0.5;\n"
        f"   ranges {ranges['current']:.2f} A, {ranges['velocity']:.0f} rad/s, "
        f"{1e3 * ranges['position']:.2f} mm"
    )
    print("   negative: flagged before observable (a frozen reading at rest, a drift below 5 std)")
    widths = [22, *([17] * len(STARTS))]
    print("   " + _row(["sensor/kind", *STARTS], widths))
    for s in FLAG:
        for k in KINDS:
            cells = [f"{s} {k}"]
            for t in STARTS.values():
                r = next(r for r in rows if r["sensor"] == s and r["kind"] == k and r["start_s"] == t)
                if r["wrong_flags"]:
                    cells.append("WRONG " + ",".join(r["wrong_flags"]))
                elif r["delay_ms"] is not None:
                    cells.append(f"{r['delay_ms']:.0f}")
                elif r["unisolated_s"] is not None:
                    cells.append("unisolated")
                elif r["observable_s"] is None:
                    cells.append("not observable")
                else:
                    cells.append("missed")
            print("   " + _row(cells, widths))
    wrong = sum(bool(r["wrong_flags"]) for r in rows)
    print(f"   {len(rows)} single-fault runs; a wrong sensor flagged in {wrong}")
    return rows


# --- 4: false flags ---------------------------------------------------------------------------------


OTHER = {"R": 2.0, "L": 3e-3, "D": 1e-3, "J": 5e-4, "Kt": 0.1, "Ke": 0.1}
"""A second actuator, so that nothing is tuned to the reference one."""


def _false_flags(args: tuple[int, float, str]) -> dict[str, Any]:
    seed, seconds, setpoint = args
    rng = np.random.default_rng(1000 + seed)
    scale = {k: float(1 + rng.uniform(-0.1, 0.1)) for k in PARAMETER_NAMES}
    plant: dict[str, Any] = {"scale": scale, "coulomb_Nm": COULOMB_NM}
    extra: dict[str, Any] = {}
    sp = {"steps": STEPS, "saturating": {"kind": "steps", "amplitude_m": 0.005, "period_s": 4.0}}.get(
        setpoint
    )
    if setpoint == "other":  # its Coulomb friction is 2 % of its own rated torque; quantised readings
        sp = {"kind": "steps", "amplitude_m": 0.0005, "period_s": 4.0}
        plant |= {"nameplate": OTHER, "coulomb_Nm": 0.02 * 0.1 * 10.0, "quantise": True}
        extra = {"control": {"design_model": "identified"}}
    c = _run(duration_s=seconds, seed=seed, setpoint=sp, plant=plant, **extra)
    return {
        "seed": seed,
        "setpoint": setpoint,
        "flag_samples": {s: int(c[FLAG[s]].sum()) for s in FLAG} | {"unisolated": int(c["unisolated"].sum())},
        "flag_events": int(sum(np.count_nonzero(np.diff(c[FLAG[s]]) > 0.5) + c[FLAG[s]][0] for s in FLAG)),
        "max_statistic": {k: float(c[f"stat_{k}"].max()) for k in "ckvp"},
    }


def false_flags(pool: Any, seeds: int, seconds: float) -> dict[str, Any]:
    jobs = [(s, seconds, "steps") for s in range(seeds)]
    jobs += [(s, seconds / 10, kind) for kind in ("saturating", "other") for s in range(seeds)]
    rows = pool.map(_false_flags, jobs)
    print(
        f"\n4. False flags: {seeds} seeds, plant off by up to 10 % in every parameter, "
        f"Coulomb {COULOMB_NM:g} N m, reference noise (alarm threshold of every statistic: 12)"
    )
    out: dict[str, Any] = {}
    labels = {
        "steps": "1 mm steps",
        "saturating": "5 mm steps (current saturates)",
        "other": "other actuator, identified, quantised",
    }
    for setpoint, secs in (("steps", seconds), ("saturating", seconds / 10), ("other", seconds / 10)):
        sel = [r for r in rows if r["setpoint"] == setpoint]
        events = sum(r["flag_events"] for r in sel)
        unisolated = sum(r["flag_samples"]["unisolated"] for r in sel)
        peak = {k: max(r["max_statistic"][k] for r in sel) for k in "ckvp"}
        label = labels[setpoint]
        print(
            f"   {label:<38} {len(sel)} x {secs:g} s: {events} flag events, {unisolated} unisolated samples; "
            f"largest statistic C {peak['c']:.1f}, K {peak['k']:.1f}, V {peak['v']:.1f}, P {peak['p']:.1f}"
        )
        out[setpoint] = {"runs": len(sel), "seconds": secs, "flag_events": events, "peak": peak, "rows": sel}
    return out


# --- 5, 6: accommodation and the step response -------------------------------------------------------


def accommodation() -> dict[str, Any]:
    print("\n5. Accommodation: tracking RMS of x_true - x_demand, relative to the fault-free run")
    out: dict[str, Any] = {}
    for amp in (0.00025, 0.0005, 0.001):
        sp = {"kind": "steps", "amplitude_m": amp, "period_s": 4.0}
        base = run_scenario(_load("fig7_speed_loss_fdia_on.toml", fault=[], setpoint=sp)).columns
        off = run_scenario(_load("fig6_speed_loss_fdia_off.toml", setpoint=sp)).columns
        on = run_scenario(_load("fig7_speed_loss_fdia_on.toml", setpoint=sp)).columns
        flagged = np.flatnonzero(on["fault_velocity"] > 0.5)
        row = {
            "off_window": _rms(off, 2.8, 7.4) / _rms(base, 2.8, 7.4),
            "on_window": _rms(on, 2.8, 7.4) / _rms(base, 2.8, 7.4),
            "off_run": _rms(off) / _rms(base),
            "on_run": _rms(on) / _rms(base),
            "flagged_s": float(on["t"][flagged[0]]),
            "cleared_after_ms": 1e3 * (on["t"][flagged[-1]] + 1e-3 - 7.4),
        }
        out[f"speed_loss_{amp * 1e3:g}mm"] = row
        print(
            f"   speed lost 2.8-7.4 s, {amp * 1e3:g} mm steps: FDIA off x{row['off_window']:.2f} "
            f"over the fault (x{row['off_run']:.2f} whole run), "
            f"on x{row['on_window']:.3f} (x{row['on_run']:.3f}); "
            f"flagged at {row['flagged_s']:.3f} s, cleared {row['cleared_after_ms']:.0f} ms after recovery"
        )
    c = run_scenario(_load("fig8_current_then_speed.toml")).columns
    base = run_scenario(_load("fig8_current_then_speed.toml", fault=[])).columns
    row = {"run": _rms(c) / _rms(base), "after_second": _rms(c, 4.5) / _rms(base, 4.5)}
    out["current_then_speed"] = row
    print(
        f"   current lost at 1 s, speed at 4.5 s, 1 mm steps: x{row['run']:.3f} whole run, "
        f"x{row['after_second']:.3f} with both lost"
    )
    return out


def step_response() -> dict[str, Any]:
    print("\n6. Step response against the design (2 Hz, zeta 0.5): overshoot [%], 2 % settling [s]")
    out: dict[str, Any] = {}
    for name, amp in (
        ("fig5_step.toml", 0.001),
        ("fig5_saturating_step.toml", 0.005),
        ("fig5_friction_inertia_nominal.toml", 0.001),
        ("fig5_friction_inertia_identified.toml", 0.001),
    ):
        r = run_scenario(_load(name))
        c, d = r.columns, r.design.pip
        up = c["t"] < 2.0
        ov, st = step_metrics(c["t"][up], c["x_true"][up], amp)
        sat = int(np.sum(np.abs(c["i_demand"]) >= 10.0 - 1e-12))
        e_ss = float(np.mean(c["x_true"][(c["t"] >= 1.5) & up] - amp))
        out[name] = {
            "overshoot": ov,
            "settling": st,
            "design": (d.overshoot_percent, d.settling_s),
            "saturated": sat,
        }
        print(
            f"   {name:<40} {ov:6.2f} % {st:6.3f} s   design {d.overshoot_percent:.2f} % "
            f"{d.settling_s:.3f} s   e_ss {1e6 * e_ss:+.2f} um   {sat} samples at the current limit"
        )
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=10, help="seeds of the false-flag runs (10)")
    parser.add_argument("--seconds", type=float, default=600.0, help="length of each false-flag run (600 s)")
    parser.add_argument("--timing-steps", type=int, default=100_000, help="control steps timed (100000)")
    parser.add_argument(
        "--schedule-seconds", type=float, default=10.0, help="wall-clock schedule length (10 s)"
    )
    parser.add_argument("--workers", type=int, default=2, help="processes for the simulations (2)")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    results: dict[str, Any] = {"step_timing": step_timing(args.timing_steps)}
    results["schedule"] = schedule(4, args.schedule_seconds)
    with Pool(args.workers) as pool:
        results["detection"] = detection(pool)
        results["accommodation"] = accommodation()
        results["step_response"] = step_response()
        results["false_flags"] = false_flags(pool, args.seeds, args.seconds)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
