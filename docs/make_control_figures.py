"""Draw the control and FDIA figures of docs/control.md (the paper's Figs. 5-8) from scenarios.

Every figure is a run of the scenario files in docs/scenarios (the same files the tests check)::

    control_fig5_step.png          1 mm step: response vs the design's; saturating step; D, J +30 %
    control_fig6_speed_loss_off.png  speed sensor lost 2.8-7.4 s, FDIA accommodation off
    control_fig7_speed_loss_on.png   the same with accommodation on
    control_fig8_current_speed.png   current lost at 1 s, then speed at 4.5 s

Usage: ``.venv/bin/python docs/make_control_figures.py [--out docs/figures]``.
"""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from actuator.control import ScenarioResult, parse_scenario, run_scenario
from actuator.control.pip import step_metrics

SCENARIOS = Path(__file__).resolve().parent / "scenarios"
DEMAND = "#7a7a7a"
TRUE = "#1f5fa8"
MEASURED = "#9a9a9a"
USED = "#d1495b"
DESIRED = "#e08a1e"
FLAG_COLOURS = {"fault_current": "#2e8b57", "fault_velocity": "#e08a1e", "fault_position": "#9400d3"}


def _run(name: str, **changes: Any) -> ScenarioResult:
    data = tomllib.loads((SCENARIOS / name).read_text()) | changes
    return run_scenario(parse_scenario(data))


def _desired(result: ScenarioResult, amplitude: float, t: np.ndarray, period: float = 4.0) -> np.ndarray:
    """The design model's response to the same steps (linear, ideal current loop)."""
    td, xd = result.design.pip.step_response(float(t[-1]) + 1e-3)
    out = np.zeros_like(t)
    for n in range(int(t[-1] // (period / 2)) + 1):  # up at every period, down at every half
        k = t >= n * period / 2
        out[k] += (1.0 if n % 2 == 0 else -1.0) * amplitude * np.interp(t[k] - n * period / 2, td, xd)
    return out


def _metrics(c: dict[str, np.ndarray], amplitude: float) -> tuple[float, float]:
    up = c["t"] < 2.0
    return step_metrics(c["t"][up], c["x_true"][up], amplitude)


def _style(ax: Axes, ylabel: str) -> None:
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)


def _flags(ax: Axes, c: dict[str, np.ndarray], keys: tuple[str, ...]) -> None:
    """Flags offset from each other for clarity, as in the paper's Fig. 8: one lane per sensor."""
    for n, key in enumerate(keys):
        ax.step(c["t"], 0.8 * c[key] + 1.2 * n, where="post", color=FLAG_COLOURS[key], lw=1.5)
        on = np.flatnonzero(c[key] > 0.5)
        if on.size:
            ax.text(c["t"][on[0]], 1.2 * n + 0.4, f" {c['t'][on[0]]:.3f} s", fontsize=7, va="center")
    ax.set_yticks([1.2 * n + 0.4 for n in range(len(keys))])
    ax.set_yticklabels([k.replace("fault_", "") for k in keys], fontsize=8)
    ax.set_ylim(-0.2, 1.2 * len(keys))
    ax.set_ylabel("fault flags (up: on)")
    ax.grid(True, axis="x", alpha=0.3)


def _measured_and_used(ax: Axes, t: np.ndarray, meas: np.ndarray, used: np.ndarray, label: str) -> None:
    """What fed the controller underneath, the reading on top: a lost reading shows as a flat line."""
    ax.plot(t, used, color=USED, lw=1.4, label=label)
    ax.plot(t, meas, color="#404040", lw=0.5, alpha=0.8, label="measured")


def fig5(out: Path) -> None:
    step = _run("fig5_step.toml", duration_s=4.0)
    sat = _run("fig5_saturating_step.toml")
    nominal = _run("fig5_friction_inertia_nominal.toml")
    ident = _run("fig5_friction_inertia_identified.toml")
    c = step.columns
    t = c["t"]
    d = step.design.pip
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), gridspec_kw={"height_ratios": [3, 2]})
    ax = axes[0, 0]
    ov, st = _metrics(c, 1e-3)
    ax.plot(t, 1e3 * c["x_demand"], color=DEMAND, lw=1, label="demand")
    ax.plot(t, 1e3 * _desired(step, 1e-3, t), color=DESIRED, lw=3, alpha=0.5, label="desired (design model)")
    ax.plot(t, 1e3 * c["x_true"], color=TRUE, lw=1, label="actuator")
    ax.set_title(
        f"1 mm steps, matched model: overshoot {ov:.1f} % (designed {d.overshoot_percent:.1f} %), "
        f"2 % settling {st:.2f} s ({d.settling_s:.2f} s)",
        fontsize=9,
    )
    _style(ax, "position [mm]")
    ax = axes[1, 0]
    ax.plot(t, c["i_demand"], color=TRUE, lw=0.6, label="current demand")
    _style(ax, "current [A]")
    ax.set_xlabel("time [s]")
    ax = axes[0, 1]
    span = sat.columns["t"] < 1.5
    ts = sat.columns["t"][span]
    ax.plot(
        ts,
        _desired(step, 1.0, ts),
        color=DESIRED,
        lw=3,
        alpha=0.5,
        label=f"desired: {d.overshoot_percent:.1f} %",
    )
    for r, amp, label, colour in (
        (sat, 5e-3, "5 mm step (current saturates)", USED),
        (nominal, 1e-3, "D, J +30 %, nominal design", MEASURED),
        (ident, 1e-3, "D, J +30 %, identified design", TRUE),
    ):
        cc = r.columns
        ax.plot(
            cc["t"][span],
            cc["x_true"][span] / amp,
            color=colour,
            lw=1.2,
            label=f"{label}: {_metrics(cc, amp)[0]:.1f} %",
        )
    ax.set_title("step responses, normalised; overshoot in the legend", fontsize=9)
    _style(ax, "position / step")
    ax.legend(loc="lower right", fontsize=8, framealpha=0.9)
    inset = ax.inset_axes((0.55, 0.42, 0.42, 0.3))
    for r, amp, colour in ((sat, 5e-3, USED), (nominal, 1e-3, MEASURED), (ident, 1e-3, TRUE)):
        cc = r.columns
        inset.plot(cc["t"][span], cc["x_true"][span] / amp, color=colour, lw=1.2)
    inset.plot(ts, _desired(step, 1.0, ts), color=DESIRED, lw=3, alpha=0.5)
    inset.set_xlim(0.22, 0.4)
    inset.set_ylim(1.10, 1.18)
    inset.set_title("peak", fontsize=7)
    inset.tick_params(labelsize=7)
    inset.grid(True, alpha=0.3)
    ax = axes[1, 1]
    ax.plot(ts, sat.columns["i_demand"][span], color=USED, lw=0.8, label="5 mm step: current demand")
    ax.axhline(10.0, color=DEMAND, ls="--", lw=0.8, label="current limit")
    _style(ax, "current [A]")
    ax.set_xlabel("time [s]")
    fig.suptitle("Fig. 5: PIP position control designed by pole placement (2 Hz, damping 0.5)", fontsize=11)
    fig.tight_layout()
    fig.savefig(out / "control_fig5_step.png", dpi=110)
    plt.close(fig)


def _speed_loss(out: Path, name: str, file: str, title: str) -> None:
    c = _run(file).columns
    t = c["t"]
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True, gridspec_kw={"height_ratios": [3, 2, 1]})
    ax = axes[0]
    ax.plot(t, 1e3 * c["x_demand"], color=DEMAND, lw=1, label="demand")
    ax.plot(t, 1e3 * c["x_true"], color=TRUE, lw=1, label="actuator")
    ax.axvspan(2.8, 7.4, color=USED, alpha=0.08, lw=0)
    _style(ax, "position [mm]")
    ax = axes[1]
    _measured_and_used(ax, t, c["w_meas"], c["w_used"], "fed to the controller")
    ax.plot(t, c["w_true"], color=TRUE, lw=0.8, ls=":", label="true")
    _style(ax, "speed [rad/s]")
    _flags(axes[2], c, ("fault_velocity",))
    axes[2].set_xlabel("time [s]")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)


def fig8(out: Path) -> None:
    c = _run("fig8_current_then_speed.toml").columns
    t = c["t"]
    fig, axes = plt.subplots(
        4, 1, figsize=(10, 9), sharex=True, gridspec_kw={"height_ratios": [3, 2, 2, 1.4]}
    )
    ax = axes[0]
    ax.plot(t, 1e3 * c["x_demand"], color=DEMAND, lw=1, label="demand")
    ax.plot(t, 1e3 * c["x_true"], color=TRUE, lw=1, label="actuator")
    _style(ax, "position [mm]")
    ax = axes[1]
    _measured_and_used(ax, t, c["w_meas"], c["w_used"], "accommodated")
    _style(ax, "speed [rad/s]")
    ax = axes[2]
    _measured_and_used(ax, t, c["i_meas"], c["i_used"], "accommodated")
    _style(ax, "current [A]")
    _flags(axes[3], c, ("fault_current", "fault_velocity", "fault_position"))
    axes[3].set_xlabel("time [s]")
    fig.suptitle("Fig. 8: current sensor lost at 1 s, speed sensor at 4.5 s, both accommodated", fontsize=11)
    fig.tight_layout()
    fig.savefig(out / "control_fig8_current_speed.png", dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "figures")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    fig5(args.out)
    _speed_loss(
        args.out,
        "control_fig6_speed_loss_off.png",
        "fig6_speed_loss_fdia_off.toml",
        "Fig. 6: speed sensor lost from 2.8 s to 7.4 s, accommodation off (detection still flags it)",
    )
    _speed_loss(
        args.out,
        "control_fig7_speed_loss_on.png",
        "fig7_speed_loss_fdia_on.toml",
        "Fig. 7: the same fault, accommodation on: the position observer's speed is fed back",
    )
    fig8(args.out)
    for p in sorted(args.out.glob("control_fig*.png")):
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
