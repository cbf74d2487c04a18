"""Draw the condition-monitoring figures of docs/condition-monitoring.md (the paper's Figs. 9-11).

Runs the experiments of `actuator.identification.experiments` on the simulator and writes three PNG files::

    fig10_friction.png   % change of R, L, D, J, Kt, Ke over seven tests of rising friction
    fig11_winding.png    the same for the inductance and resistance experiment
    fig9_fit.png         one second of measured vs model current and speed, R_T^2 in the titles

Usage: ``.venv/bin/python docs/make_figures.py [--out docs/figures] [--seed 1]`` (``make figures``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from actuator.identification.experiments import (
    ChangeExperiment,
    FitExample,
    fit_example,
    friction_experiment,
    winding_experiment,
)
from actuator.model.params import PARAMETER_NAMES

LABELS = {
    "R": "resistance R",
    "L": "inductance L",
    "D": "friction D",
    "J": "inertia J",
    "Kt": "torque constant $K_t$",
    "Ke": "back-emf constant $K_e$",
}
ESTIMATE = "#1f5fa8"
TRUTH = "#d1495b"
MEASURED = "#9a9a9a"
INPUT_TITLE = "input: band-limited white noise (100 Hz, 2 V rms) on a 2 V offset"

# Panels of parameters that hardly move get at least this half-range [%], so that estimation
# noise of a few tenths of a percent is not blown up to fill the panel.
MIN_HALF_RANGE_PERCENT = 2.0


def _style() -> None:
    plt.rcParams.update(
        {
            "font.size": 10,
            "axes.titlesize": 11,
            "axes.labelsize": 10,
            "axes.grid": True,
            "grid.alpha": 0.3,
            "axes.spines.top": False,
            "axes.spines.right": False,
            "savefig.dpi": 150,
        }
    )


def change_figure(exp: ChangeExperiment, title: str, changed: tuple[str, ...]) -> Figure:
    """Six small multiples of % change vs test number, estimate with +/-std and the truth.

    Panels of the parameters in ``changed`` carry an inset with the estimation error
    (estimate - truth) on a scale where the std whiskers show; the others are drawn on a scale of
    a few percent, which is where their estimation noise lives.
    """
    fig, axes = plt.subplots(2, 3, figsize=(10.5, 6.4), sharex=True, layout="constrained")
    n = exp.test_numbers
    for ax, name in zip(axes.ravel(), PARAMETER_NAMES, strict=True):
        est = exp.change_percent[name]
        std = exp.std_percent[name]
        true = exp.true_change_percent[name]
        ax.axhline(0.0, color="black", lw=0.6, alpha=0.5)
        ax.plot(n, true, "--", color=TRUTH, lw=1.4, label="true change", zorder=2)
        ax.errorbar(
            n,
            est,
            yerr=std,
            fmt="o",
            ms=4.5,
            color=ESTIMATE,
            ecolor=ESTIMATE,
            elinewidth=1.2,
            capsize=4,
            label="estimate ±1 std",
            zorder=3,
        )
        if name in changed:
            # Leave the top 40 % of the panel to the error inset; the rising line stays below it.
            top = float(np.nanmax(np.r_[est + std, true]))
            bottom = min(-0.06 * top, float(np.nanmin(est - std)))
            ax.set_ylim(bottom, bottom + (top - bottom) / 0.58)
            ax.set_yticks([v for v in ax.get_yticks() if bottom <= v <= 1.05 * top])
            _error_inset(ax, n, est - true, std)
        else:
            half = max(MIN_HALF_RANGE_PERCENT, 1.25 * float(np.nanmax(np.abs(est) + std)))
            ax.set_ylim(-half, half)
            ax.text(
                0.97,
                0.04,
                f"max |change| {float(np.nanmax(np.abs(est))):.2f} %",
                transform=ax.transAxes,
                ha="right",
                va="bottom",
                fontsize=9,
                color="#333333",
            )
        ax.set_title(LABELS[name])
        ax.set_xticks(n)
    for ax in axes[-1]:
        ax.set_xlabel("test number")
    for ax in axes[:, 0]:
        ax.set_ylabel("change vs nominal [%]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.suptitle(title, fontsize=12)
    fig.legend(handles, labels, loc="outside lower center", ncols=2, frameon=False, fontsize=9.5)
    return fig


def _error_inset(ax: Axes, n: np.ndarray, error: np.ndarray, std: np.ndarray) -> None:
    """Inset with the estimation error (estimate - true) and its +/-std, on a scale where it shows."""
    inset = ax.inset_axes((0.12, 0.63, 0.85, 0.26))
    inset.axhline(0.0, color=TRUTH, lw=1.0, ls="--")
    inset.errorbar(n, error, yerr=std, fmt="o", ms=3, color=ESTIMATE, elinewidth=1.0, capsize=2.5)
    half = max(1.0, 1.2 * float(np.nanmax(np.abs(error) + std)))
    inset.set_ylim(-half, half)
    inset.set_xticks(n)
    inset.set_xticklabels([])
    inset.tick_params(labelsize=7.5, pad=1.5)
    inset.set_title("error (estimate − true) [% points]", fontsize=8, pad=2)
    inset.grid(alpha=0.3)


def fit_figure(ex: FitExample, start_s: float, length_s: float, zoom_s: float) -> Figure:
    """Input, current and speed: a window of the test on the left, a zoom into it on the right.

    The measurement is a wide grey line and the model a thin blue one on top, so the sensor noise
    shows as the grey fringe around the model.
    """
    fig, axes = plt.subplots(
        3,
        2,
        figsize=(11.5, 7.6),
        layout="constrained",
        height_ratios=[1.0, 1.6, 1.6],
        width_ratios=[3.0, 1.0],
        sharex="col",
    )
    zoom_start = start_s + 0.5 * (length_s - zoom_s)
    rows = (
        ("input u [V]", ex.u, None, None),
        ("current [A]", ex.current, ex.current_model, "current"),
        ("speed [rad/s]", ex.speed, ex.speed_model, "speed"),
    )
    for col, (t0, span) in enumerate(((start_s, length_s), (zoom_start, zoom_s))):
        sel = (ex.t >= t0) & (ex.t < t0 + span)
        t = ex.t[sel]
        for row, (label, meas, model, key) in enumerate(rows):
            ax = axes[row, col]
            if model is None:
                ax.plot(t, meas[sel], color="#333333", lw=0.9)
            else:
                ax.plot(t, meas[sel], color=MEASURED, lw=2.2, alpha=0.8, label="measured")
                ax.plot(t, model[sel], color=ESTIMATE, lw=0.9, label="model")
            if col == 0:
                ax.set_ylabel(label)
                if key is not None:
                    ax.set_title(
                        f"{key}: $R_T^2$ = {ex.fit_percent[key]:.2f} %   "
                        f"(perfect model: {ex.noise_floor_percent[key]:.2f} %)",
                        loc="left",
                    )
                else:
                    ax.set_title(INPUT_TITLE, loc="left")
            else:
                ax.set_title(f"zoom {t0:.2f}-{t0 + span:.2f} s", fontsize=9.5)
        axes[0, 0].axvspan(zoom_start, zoom_start + zoom_s, color="#f2c14e", alpha=0.25, lw=0)
        axes[-1, col].set_xlabel("time [s]")
    handles, labels = axes[1, 0].get_legend_handles_labels()
    fig.suptitle(
        f"Identified model against the measurement, nominal actuator, {length_s:g} s of a "
        f"{ex.t[-1] + ex.t[1]:g} s test: overall $R_T^2$ = {ex.fit_percent['overall']:.2f} %",
        fontsize=12,
    )
    fig.legend(handles, labels, loc="outside lower center", ncols=2, frameon=False, fontsize=9.5)
    return fig


def _max_ratio(exp: ChangeExperiment, driver: str, others: tuple[str, ...]) -> float:
    """Largest |apparent change of another parameter| / |estimated change of the driver|."""
    moved = exp.true_change_percent[driver] != 0.0
    scale = np.abs(exp.change_percent[driver][moved])
    return max(float(np.max(np.abs(exp.change_percent[k][moved]) / scale)) for k in others)


def _summary(friction: ChangeExperiment, winding: ChangeExperiment, example: FitExample) -> list[str]:
    """The numbers quoted in docs/condition-monitoring.md."""
    z = np.abs(friction.error_in_std("D"))
    lr = {k: float(np.max(np.abs(winding.change_percent[k] - winding.true_change_percent[k]))) for k in "LR"}
    return [
        f"friction: max |D error| {z.max():.2f} std; max cross-coupling "
        f"{_max_ratio(friction, 'D', ('R', 'L', 'J', 'Kt', 'Ke')):.4f} of the D change",
        f"winding: max |error| L {lr['L']:.3f} points, R {lr['R']:.3f} points; D, J, Kt, Ke move at most "
        f"{_max_ratio(winding, 'L', ('D', 'J', 'Kt', 'Ke')):.4f} of the L change",
        "fit R_T^2 [%]: "
        + ", ".join(
            f"{k} {v:.2f} (perfect model {example.noise_floor_percent[k]:.2f})"
            for k, v in example.fit_percent.items()
        ),
    ]


def main(argv: list[str] | None = None) -> int:
    """Run the experiments and write the figures; print where they went and the key numbers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures"), help="output folder")
    parser.add_argument("--seed", type=int, default=1, help="experiment seed (default 1)")
    args = parser.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    _style()

    friction = friction_experiment(seed=args.seed)
    fig = change_figure(
        friction,
        "Increasing friction: seven 4 s tests, D from nominal to +60 % (paper Fig. 10)",
        changed=("D",),
    )
    fig.savefig(out / "fig10_friction.png")
    plt.close(fig)

    winding = winding_experiment(seed=args.seed)
    fig = change_figure(
        winding,
        "Winding change: nominal, L +20 % with R +13 %, L +50 % with R +20 % (paper Fig. 11)",
        changed=("R", "L"),
    )
    fig.savefig(out / "fig11_winding.png")
    plt.close(fig)

    example = fit_example(seed=args.seed)
    fig = fit_figure(example, start_s=1.0, length_s=1.0, zoom_s=0.1)
    fig.savefig(out / "fig9_fit.png")
    plt.close(fig)

    for exp in (friction, winding):
        print(exp.name)
        for name in PARAMETER_NAMES:
            cells = "  ".join(
                f"{c:+7.2f}±{s:.2f}"
                for c, s in zip(exp.change_percent[name], exp.std_percent[name], strict=True)
            )
            print(f"  {name:>2}: {cells}")
    for line in _summary(friction, winding, example):
        print(line)
    print(f"wrote {out / 'fig10_friction.png'}, {out / 'fig11_winding.png'}, {out / 'fig9_fit.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
