"""Draw the closed-loop identification figure of docs/closed-loop-identification.md (EMPS rig).

Identifies the EMPS benchmark's estimation record (``DATA_EMPS.mat``, demand and position only)
with `actuator.identification.closed_loop` and writes::

    loop_emps_fit.png   measured against simulated position over the whole record, the
                        simulation error, and the same for the IDIM-LS parameters

Usage: ``.venv/bin/python docs/make_loop_figures.py [--data PATH] [--out docs/figures]``
(``make figures``; the data sit in ``../shared/data/emps/`` beside the clone, or ``EMA_EMPS_DATA``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actuator.identification import LOAD_PARAMETER_NAMES, identify_loop, simulate_position
from bench.closed_loop_id_emps import EMPS_PATH, idim_ls, load_emps

MEASURED = "#9a9a9a"
ESTIMATE = "#1f5fa8"
PEER = "#d1495b"


def main(argv: list[str] | None = None) -> int:
    """Identify EMPS and write the figure; print where it went."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=EMPS_PATH, help="DATA_EMPS.mat")
    parser.add_argument("--out", type=Path, default=Path("docs/figures"), help="output folder")
    args = parser.parse_args(argv)
    data = load_emps(args.data)
    r = identify_loop(data.vir, data.qm, data.rate_hz, data.gtau, keep_simulated=True)
    if not r.accepted or r.simulated is None:
        print(f"EMPS refused: {r.reasons}", file=sys.stderr)
        return 1
    peer = idim_ls(data.qm, data.gtau * data.vir, data.rate_hz)
    peer_params = dict(zip(LOAD_PARAMETER_NAMES, peer.theta.tolist(), strict=True))
    x_peer, _ = simulate_position(peer_params, data.vir, data.rate_hz, data.gtau, x0=float(data.qm[0]))
    fit_peer = 100.0 * (1.0 - np.var(data.qm - x_peer) / np.var(data.qm))

    plt.rcParams.update({"font.size": 10, "axes.grid": True, "grid.alpha": 0.3, "savefig.dpi": 150})
    fig, (top, mid, bottom) = plt.subplots(
        3, 1, figsize=(10, 7.4), sharex=True, layout="constrained", height_ratios=(2.2, 1.3, 1.0)
    )
    t = data.t
    top.plot(t, 1e3 * data.qm, color=MEASURED, lw=2.6, label="measured position qm")
    top.plot(t, 1e3 * r.simulated, color=ESTIMATE, lw=1.0, label="simulated from the demand (ours)")
    top.set_ylabel("position [mm]")
    p = r.parameters
    top.set_title(
        f"EMPS: M = {p['mass_kg']:.1f} kg, Fv = {p['viscous_Ns_per_m']:.0f} N s/m, "
        f"Fc = {p['coulomb_N']:.1f} N, offset = {p['offset_N']:.2f} N; "
        f"R_T^2 = {r.fit_percent['position']:.2f} %"
    )
    top.legend(loc="upper right", frameon=False)
    mid.plot(t, 1e3 * (data.qm - r.simulated), color=ESTIMATE, lw=1.0, label="ours")
    mid.plot(t, 1e3 * (data.qm - x_peer), color=PEER, lw=1.0, label=f"IDIM-LS parameters ({fit_peer:.2f} %)")
    mid.axhline(0.0, color="black", lw=0.6)
    mid.set_ylabel("measured - simulated [mm]")
    mid.legend(loc="upper left", frameon=False, ncols=2)
    bottom.plot(t, data.vir, color="#444444", lw=0.7)
    bottom.set_ylabel("demand vir [V]")
    bottom.set_xlabel("time [s]")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "loop_emps_fit.png")
    plt.close(fig)
    print(
        f"wrote {out / 'loop_emps_fit.png'}: R_T^2 ours {r.fit_percent['position']:.3f} %, "
        f"peer {fit_peer:.3f} %"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
