"""Live loop benchmark: 4 actuators in closed loop at 1 kHz over CAN, in wall-clock time.

Run: ``.venv/bin/python bench/live_loop.py [--seconds 30] [--quick] [--configs spin/off,...]
[--no-serve] [--profile] [--json F]``; about 3 minutes, ``--quick`` (5 s each) about 1.

The issue's target: at 1 kHz live on this machine the loop misses fewer than 1 % of its
deadlines with 4 actuators. Four simulated actuators (`gateway.sim.SimulatedNode`, healthy
reference, node ids 0-3) and the gateway (`gateway.service.GatewayService` with
`gateway.control.LiveLoops`, default `LoopConfig`: 1 mm steps every 4 s) meet on a python-can
``virtual`` bus and run in one thread with `gateway.runtime.run_realtime`, built by the product's
own composition root (`gateway.app.Gateway`) as ``ema gateway --simulate 4 --closed-loop all``
builds them; no perturbation tests, no backend. Each configuration
(wait = sleep or spin; Rerun view off, ``save:FILE.rrd`` or ``serve`` in its child process)
warms up until the four loops run, then is measured for ``--seconds``:

* **Gateway side**, per control step: lateness = demand send time - feedback reception time
  (of the demands sent); a missed deadline is lateness over one period, a next feedback that
  arrived before the demand left, or a stale feedback left unanswered because a newer one was
  waiting (the gateway's own count, `LoopTiming.missed`); the period between feedbacks (mean,
  std = jitter); the loop's compute time.
* **Node side**: samples whose demand did not arrive before the next sample
  (``late_demands / controlled_samples``, summed over the nodes); drive-offs on the node's
  demand time-out, loops the gateway stopped, FDIA sensor flags raised.
* **Machine stalls**, seen from the loop itself (no watchdog thread): the wall time of every
  checkpoint of the loop (each node sample, each control step, the ends of each poll, tick and
  wait). None of our work between two checkpoints takes 0.5 ms, so a longer gap (beyond the
  wait the loop asked for) is time the process did not run: the VM descheduled by its host
  ("frozen": the thread's CPU clock ran on), the guest running something else ("preempted"),
  a wait that ended late ("wait"), or a garbage collection (told apart by `gc.callbacks`: our
  software). Stalls are the gaps over 2 ms; the shorter ones are counted apart. A gap's
  *shadow* lasts until the simulated nodes have caught up with real time; misses in a shadow,
  and the run of consecutive misses of that actuator continuing it, are the machine's. Misses
  outside the shadows of the stalls, and outside those of every gap ("while the loop ran": our
  software only), are reported with the lateness of the demands sent while the loop ran.
* **CPU**: this process's CPU time per wall second (all its threads), the Rerun view's
  processes', every other process's (the machine's other load), and the guest's steal time.

The probe (`ProbeObserver`, on the gateway's public measurement hooks,
`gateway.observer.RunObserver`) adds about 1 us per checkpoint. Last, the **software budget**:
the same four loops and nodes in simulated time (`gateway.runtime.run_simulated`: no waiting, no
stalls), CPU per 1 ms period; with ``--profile``, where that CPU goes (cProfile). ``--gc-freeze``
and ``--view-nice N`` try changes the product does not make. Leftover ``rerun`` servers of
``serve`` runs are ended.

``--starve sigstop|hog|both`` measures the degraded mode instead (`gateway.control.DeadlineHealth`):
the four loops on the real clock while a child process stops this one with SIGSTOP for
``--burst-ms`` (50-200 ms) every 0.5-1.5 s and lets it go with SIGCONT, or while one spinning
process per CPU hogs the machine; each with the degraded mode and without it
(``HealthLimits(degrade=False)``). It prints the missed deadlines, the loop-seconds degraded, the
FDIA sensor flags (no fault is injected: every flag is false) and how far the actuators went
beyond their profile's range.

This script parses the options and prints the tables; its parts: ``live_loop_rig.py`` (constants,
the gateway it builds, the log counter), ``live_loop_probe.py`` (the probe and ``/proc``),
``live_loop_run.py`` (one configuration), ``live_loop_budget.py`` (the software budget) and
``live_loop_starve.py`` (``--starve``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("RERUN_ANALYTICS", "0")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.live_loop_budget import budget, report_budget
from bench.live_loop_rig import N_ACTUATORS, STALL_S, pct
from bench.live_loop_run import Experiment, Result, run_config
from bench.live_loop_starve import report_starved, run_starved

BOUNDS_MS = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 10.0)  # the lateness distribution's bins [ms]


def q_ms(x: np.ndarray, q: float) -> float:
    """The ``q`` quantile of ``x`` [s] in ms, 0 when ``x`` is empty."""
    return 1e3 * float(np.quantile(x, q)) if x.size else 0.0


def report(results: list[Result]) -> None:
    """Print the tables."""
    print(
        "\n1. gateway side: control steps, missed deadlines (stale: a newer feedback was waiting, no demand"
        "\n   sent; counted missed), lateness of the demands sent [ms], period [ms], compute [us]"
    )
    print(
        f"   {'config':<12} {'steps':>7} {'missed':>7} {'%':>6} {'stale':>6}  {'p50':>6} {'p90':>6} "
        f"{'p99':>6} {'p99.9':>7} {'max':>7}  {'period':>7} {'jitter':>7}  {'compute':>7}"
    )
    for r in results:
        x = r.lateness
        print(
            f"   {r.name:<12} {r.steps:>7} {r.missed:>7} {pct(r.missed, r.steps):>6.2f} {r.unanswered:>6}  "
            f"{q_ms(x, 0.5):>6.3f} {q_ms(x, 0.9):>6.3f} {q_ms(x, 0.99):>6.3f} {q_ms(x, 0.999):>7.2f} "
            f"{1e3 * x.max() if x.size else 0:>7.1f}  {1e3 * r.period_mean:>7.4f} "
            f"{1e3 * r.period_std:>7.3f}  {1e6 * r.compute_mean:>7.1f}"
        )
    bins = "  ".join(f"<={b:g}" for b in BOUNDS_MS)
    print(
        f"\n2. lateness distribution: share of the demands sent [%] with lateness [ms] "
        f"{bins}  >{BOUNDS_MS[-1]:g}"
    )
    for r in results:
        counts = np.bincount(np.searchsorted(BOUNDS_MS, 1e3 * r.lateness), minlength=len(BOUNDS_MS) + 1)
        cells = "  ".join(f"{pct(int(c), r.lateness.size):6.3f}" for c in counts)
        print(f"   {r.name:<12} {cells}")
    print(
        "\n3. machine stalls: gaps > 2 ms in the loop's checkpoints (beyond the waits it asked for): count,"
        "\n   total, max [ms]; wait = woken late, frozen = descheduled while running (the thread's CPU clock"
        "\n   ran on: the VM), preempted = not running (CPU clock stopped: the guest ran something else);"
        "\n   shorter gaps 0.5-2 ms; share of the wall time lost in all gaps; steal time per /proc/stat;"
        "\n   garbage collections (count, total, max, and gaps they explain: our software)"
    )
    print(
        f"   {'config':<12} {'stalls':>6} {'total':>7} {'max':>6}  {'wait':>4} {'frozen':>6} {'preempt':>7}  "
        f"{'gaps':>5} {'total':>6}  {'lost':>5}  {'steal':>5}  {'GCs':>4} {'total':>6} {'max':>5} {'gaps':>4}"
    )
    for r in results:
        big = [st for st in r.stalls if st.duration > STALL_S and not st.gc]
        small = [st for st in r.stalls if st.duration <= STALL_S and not st.gc]
        kinds = [st.kind for st in big]
        lost = sum(st.duration for st in r.stalls)
        print(
            f"   {r.name:<12} {len(big):>6} {1e3 * sum(st.duration for st in big):>7.1f} "
            f"{1e3 * max((st.duration for st in big), default=0.0):>6.1f}  {kinds.count('wait'):>4} "
            f"{kinds.count('frozen'):>6} {kinds.count('preempted'):>7}  {len(small):>5} "
            f"{1e3 * sum(st.duration for st in small):>6.1f}  {pct(lost, r.wall):>4.1f}%  "
            f"{1e3 * r.steal * r.wall:>5.0f}  {r.gc_n:>4} {1e3 * r.gc_total:>6.1f} {1e3 * r.gc_max:>5.2f} "
            f"{sum(st.gc for st in r.stalls):>4}"
        )
    print(
        "\n4. whose misses: gateway misses outside the shadows of the stalls > 2 ms, and outside those of"
        "\n   every gap > 0.5 ms (misses while the loop ran: our software); node-side late demands (and"
        "\n   outside the stalls); lateness of the demands sent while the loop ran [ms]; drive-offs on the"
        "\n   node's demand time-out, loops stopped, FDIA sensor flags raised"
    )
    print(
        f"   {'config':<12} {'missed':>6} {'outside':>7} {'%':>6} {'running':>7} {'%':>6}  "
        f"{'node late':>15} {'%':>6} {'outside':>7}  {'p99':>5} {'p99.9':>5} {'max':>5}  "
        f"{'t-outs':>6} {'stops':>5} {'flags':>5}"
    )
    for r in results:
        q = r.lateness_running
        print(
            f"   {r.name:<12} {r.missed:>6} {r.misses_outside:>7} {pct(r.misses_outside, r.steps):>6.3f} "
            f"{r.misses_outside_any:>7} {pct(r.misses_outside_any, r.steps):>6.3f}  "
            f"{r.node_late:>6}/{r.node_samples:<8} {pct(r.node_late, r.node_samples):>6.2f} "
            f"{r.node_late_outside:>7}  {q_ms(q, 0.99):>5.2f} {q_ms(q, 0.999):>5.2f} "
            f"{1e3 * q.max() if q.size else 0:>5.2f}  {r.demand_timeouts:>6} {len(r.loop_stops):>5} "
            f"{r.fdia_flags:>5}"
        )
    print("\n5. CPU [% of one core] over the measurement; loop iterations per second")
    print(f"   {'config':<12} {'process':>7} {'view':>6} {'others':>6} {'steal':>6}  {'iter/s':>7}  rrd")
    for r in results:
        rrd = f"{r.rrd_bytes / 1e6:.1f} MB" if r.rrd_bytes is not None else "-"
        print(
            f"   {r.name:<12} {100 * r.cpu:>7.1f} {100 * r.cpu_children:>6.1f} {100 * r.cpu_other:>6.1f} "
            f"{100 * r.steal:>6.1f}  {r.iterations / r.wall:>7.0f}  {rrd}"
        )
    for r in results:
        for text in r.loop_stops[:3]:
            print(f"   {r.name}: {text}")


CONFIGS: tuple[tuple[str, str], ...] = (
    ("sleep", "off"),
    ("spin", "off"),
    ("sleep", "save"),
    ("spin", "save"),
    ("spin", "serve"),
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="measured time per configuration (30 s)")
    parser.add_argument("--quick", action="store_true", help="5 s per configuration (a smoke run)")
    parser.add_argument("--no-serve", action="store_true", help="skip the configuration with a Rerun server")
    parser.add_argument(
        "--configs",
        default=",".join(f"{w}/{v}" for w, v in CONFIGS),
        help="comma list of WAIT/VIEW to run, WAIT sleep|spin, VIEW off|save|serve (all five)",
    )
    parser.add_argument(
        "--profile", action="store_true", help="also say where a period's CPU goes (cProfile, simulated time)"
    )
    parser.add_argument(
        "--gc-freeze", action="store_true", help="experiment: gc.freeze() when the measurement starts"
    )
    parser.add_argument(
        "--view-nice", type=int, default=0, help="experiment: run the Rerun view's processes at this niceness"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the nodes' sensor noise (0)")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    parser.add_argument(
        "--starve",
        choices=("sigstop", "hog", "both"),
        help="instead: starve the loops (SIGSTOP bursts from a child, or a CPU hog of one spinning "
        "process per CPU) with the degraded mode and without it, and compare",
    )
    parser.add_argument(
        "--burst-ms", default="50,200", help="--starve sigstop: range of the stops' lengths [ms] (50,200)"
    )
    args = parser.parse_args()
    seconds = 5.0 if args.quick else args.seconds
    if args.starve:
        lo, _, hi = args.burst_ms.partition(",")
        try:
            burst = (float(lo) / 1e3, float(hi or lo) / 1e3)
        except ValueError:
            parser.error(f"--burst-ms takes LO,HI in ms, got {args.burst_ms!r}")
        kinds = ("sigstop", "hog") if args.starve == "both" else (args.starve,)
        load = os.getloadavg()
        print(
            f"starved live loops: {N_ACTUATORS} actuators at 1 kHz, {seconds:g} s per run; "
            f"{os.cpu_count()} CPUs, load {load[0]:.2f} {load[1]:.2f} at start; "
            f"stops of {1e3 * burst[0]:g}-{1e3 * burst[1]:g} ms"
        )
        starved = []
        for kind in kinds:
            for guarded in (False, True):
                sr = run_starved(kind, guarded, seconds, args.seed, burst)
                print(f"   {sr.name}: {sr.flags} false flag(s), {sr.episodes} degraded", flush=True)
                starved.append(sr)
        report_starved(starved)
        if args.json:
            args.json.write_text(json.dumps([vars(x) for x in starved], indent=2))
        return 0
    configs = []
    for item in args.configs.split(","):
        wait, _, view = item.strip().partition("/")
        if wait not in ("sleep", "spin") or view not in ("off", "save", "serve"):
            parser.error(
                f"--configs item {item!r} is not WAIT/VIEW with WAIT sleep|spin, VIEW off|save|serve"
            )
        if not (args.no_serve and view == "serve"):
            configs.append((wait, view))
    exp = Experiment(args.gc_freeze, args.view_nice)
    load = os.getloadavg()
    print(
        f"live loop: {N_ACTUATORS} actuators at 1 kHz in closed loop over a virtual CAN bus, "
        f"{seconds:g} s per configuration; {os.cpu_count()} CPUs, load {load[0]:.2f} {load[1]:.2f} at start; "
        f"experiments: {exp.describe()}"
    )
    results = []
    for wait, view in configs:
        r = run_config(wait, view, seconds, args.seed, exp)
        print(
            f"   {r.name:<12} {r.steps} steps, {r.missed} missed ({pct(r.missed, r.steps):.2f} %), "
            f"{sum(st.duration > STALL_S for st in r.stalls)} stalls > 2 ms, {r.misses_outside} misses "
            f"outside them, {r.misses_outside_any} while the loop ran",
            flush=True,
        )
        results.append(r)
    report(results)
    report_budget(budget(10.0, args.seed), budget(5.0, args.seed, profile=True) if args.profile else None)
    if args.json:
        figures = [
            {
                "config": r.name,
                "steps": r.steps,
                "missed": r.missed,
                "misses_outside_stalls": r.misses_outside,
                "misses_while_running": r.misses_outside_any,
                "lateness_ms": {f"p{q * 100:g}": q_ms(r.lateness, q) for q in (0.5, 0.9, 0.99, 0.999, 1.0)},
                "period_mean_ms": 1e3 * r.period_mean,
                "period_std_ms": 1e3 * r.period_std,
                "node_late": r.node_late,
                "node_samples": r.node_samples,
                "stalls": sum(st.duration > STALL_S for st in r.stalls),
                "gap_total_ms": 1e3 * sum(st.duration for st in r.stalls),
                "cpu_process": r.cpu,
                "cpu_view": r.cpu_children,
            }
            for r in results
        ]
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
