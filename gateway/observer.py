"""Hooks into a running gateway, for measuring it: what `bench/live_loop.py` records.

A `RunObserver` is told where the run loop is (`checkpoint`), how long it means to wait
(`waiting`), each simulated node's sample (`node_sample`), each control step (`control_step`) and
each loop that stops (`loop_stopped`). Every method here does nothing: subclass it and override
what you need, then give it to `gateway.app.Gateway` (``observer=``). Without an observer the
gateway calls none of these (one ``is None`` test per hook).

The calls come from the gateway's own thread, in the middle of its 1 kHz loop: an observer must
be quick and must not block.
"""

from __future__ import annotations

__all__ = ["CHECKPOINTS", "RunObserver"]

CHECKPOINTS: tuple[str, ...] = ("poll", "polled", "tick", "ticked", "wait", "waited", "node", "step")
"""Where `RunObserver.checkpoint` is called: before and after the nodes' poll, the service's tick
and the run loop's wait; after each node sample (``node``) and each feedback the loops took
(``step``)."""


class RunObserver:
    """Measurement hooks of a gateway run; every method does nothing."""

    def checkpoint(self, where: str) -> None:
        """The run passed ``where``, one of `CHECKPOINTS`."""

    def waiting(self, seconds: float) -> None:
        """The run loop is about to wait ``seconds`` on purpose (called after the ``wait`` checkpoint)."""

    def node_sample(self, node_id: int, t: float, demand_timed_out: bool, late_demand: bool) -> None:
        """A simulated node took the sample due at ``t`` [s, the node's clock].

        ``demand_timed_out``: this sample turned the drive off for want of a demand;
        ``late_demand``: the demand this sample used did not answer the feedback before it.
        """

    def control_step(self, node_id: int, rx: float, tx: float, missed: int, answered: bool) -> None:
        """The live loop of ``node_id`` took a feedback received at ``rx`` and was done at ``tx``
        [s, frame time]; ``missed`` deadlines were counted at it; ``answered``: a demand was sent."""

    def loop_stopped(self, actuator: str, text: str) -> None:
        """The live loop of ``actuator`` stopped, for the reason ``text``."""
