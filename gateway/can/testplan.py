"""The test plan: what the gateway asks of a node (duration, rate, perturbation design), and the
excitation the node generates from it (`TestPlan.excitation`, the same code the simulated nodes run).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from actuator.identification.perturbation import PerturbationDesign, split_seed
from gateway.can import protocol as wire
from gateway.can.protocol import Protocol

__all__ = ["TestPlan"]


@dataclass(frozen=True)
class TestPlan:
    """The perturbation test the gateway asks for.

    Parameters
    ----------
    duration_s : float
        Length [s] (0.01 s steps, at most 10.23 s).
    rate_hz : float
        Sample rate [Hz] (whole hertz, 50-4095): one TestData frame per sample.
    design : PerturbationDesign
        Excitation: signal, RMS [V], bandwidth [Hz], offset [V].
    seed : int
        Seed of the excitation, 0-4095.
    """

    __test__ = False
    duration_s: float = 4.0
    rate_hz: float = 1000.0
    design: PerturbationDesign = field(default_factory=PerturbationDesign)
    seed: int = 0

    @property
    def n_samples(self) -> int:
        """Samples in the test."""
        return round(self.duration_s * self.rate_hz)

    def command(self) -> wire.TestCommand:
        """The TestCommand frame payload that starts this test."""
        d = self.design
        return wire.TestCommand(
            command=int(wire.Command.START),
            signal=int(wire.TestSignal.PRBS if d.signal == "prbs" else wire.TestSignal.NOISE),
            seed=self.seed,
            duration=self.duration_s,
            sample_rate=self.rate_hz,
            amplitude=d.amplitude_v,
            bandwidth=d.bandwidth_hz,
            offset=d.offset_v,
        )

    @classmethod
    def from_command(cls, cmd: wire.TestCommand) -> TestPlan:
        """The plan a TestCommand frame carries (as decoded, on the protocol's steps)."""
        signal: Literal["noise", "prbs"] = "prbs" if cmd.signal == wire.TestSignal.PRBS else "noise"
        design = PerturbationDesign(signal, _tidy(cmd.amplitude), _tidy(cmd.bandwidth), _tidy(cmd.offset))
        return cls(_tidy(cmd.duration), _tidy(cmd.sample_rate), design, cmd.seed)

    def excitation(self, proto: Protocol) -> tuple[NDArray[np.float64], bool]:
        """The input a node applies in this test [V], and whether it had to be clipped.

        The design's sequence (`PerturbationDesign.input`) from the excitation seed
        ``split_seed(seed)[0]``, clipped to TestData.Voltage's range and rounded to its 12.5 mV
        step: what the simulated nodes apply, and what the capture rebuilds a lost sample's
        input from.

        Raises
        ------
        ValueError
            If the design cannot be generated (e.g. a bandwidth above half the rate: a node
            refuses such a test with BadParameters).
        """
        u = self.design.input(self.n_samples, self.rate_hz, split_seed(self.seed)[0])
        lo, hi = proto.limits("TestData", "voltage")
        clipped = bool(u.size and (u.min() < lo or u.max() > hi))
        return proto.on_grid("TestData", "voltage", np.clip(u, lo, hi)), clipped

    def check(self, proto: Protocol) -> None:
        """Refuse a plan the protocol cannot carry exactly.

        Raises
        ------
        ValueError
            One line: which setting and what the protocol allows.
        """
        d = self.design
        wanted = {
            "duration": self.duration_s,
            "sample_rate": self.rate_hz,
            "amplitude": d.amplitude_v,
            "bandwidth": d.bandwidth_hz,
            "offset": d.offset_v,
        }
        for name, value in wanted.items():
            lo, hi = proto.limits("TestCommand", name)
            lsb = proto.resolution("TestCommand", name)
            if not lo <= value <= hi or abs(value / lsb - round(value / lsb)) > 1e-6:
                raise ValueError(
                    f"test {name.replace('_', ' ')} {value:g} cannot be sent: the protocol carries "
                    f"{lo:g} to {hi:g} in steps of {lsb:g}"
                )
        if not 0 <= self.seed <= 4095:
            raise ValueError(f"test seed {self.seed} must be 0-4095")
        if not 0 < d.bandwidth_hz < self.rate_hz / 2:
            raise ValueError(f"test bandwidth {d.bandwidth_hz:g} Hz must be below half the rate")
        if not 10 <= self.n_samples <= 65535:
            raise ValueError(f"a test of {self.n_samples} samples is outside 10-65535")


def _tidy(v: float) -> float:
    """A decoded value without the float noise of raw x scale (``4.0000000001`` -> ``4.0``)."""
    return float(round(v, 9))
