"""Which design each live loop runs: the nameplate one to engage, a new one from the backend.

Every ``estimate_poll_s`` the loop asks the backend for the actuator's latest accepted estimate
(of a perturbation test, or of a closed-loop test with ``design_from="loop-tests"``); a new one
is designed from (`design_from_estimate`) and switched to bumplessly. Designs and polls run as
jobs, off the loop's thread (a design takes about 20 ms); an estimate no design can be made
from is not tried again.
"""

from __future__ import annotations

import logging

from actuator.control.loop import ControlStep, LoopDesign
from gateway.control.config import EstimateSource, LoopConfig
from gateway.control.designs import LoopDesigns
from gateway.control.state import LoopState
from gateway.jobs import Jobs

__all__ = ["Redesigns"]

log = logging.getLogger("gateway")


class Redesigns:
    """The design jobs and estimate polls of the loops of one gateway.

    Parameters
    ----------
    config : LoopConfig
        The specification and the poll period.
    jobs : Jobs
        Where designs and estimate requests run.
    estimates : EstimateSource or None
        The backend (None: nameplate designs only).
    """

    def __init__(self, config: LoopConfig, jobs: Jobs, estimates: EstimateSource | None) -> None:
        self.config = config
        self.jobs = jobs
        self.estimates = estimates
        self.designs = LoopDesigns(config)

    def nameplate(self, lp: LoopState) -> None:
        """Start the design a loop engages with (from the nameplate), unless one is on its way."""
        if lp.design_job is None:
            ident = lp.ident
            lp.refusing = None
            lp.design_job = self.jobs.submit(lambda: (self.designs.nameplate(ident), "nameplate"))

    def poll(self, lp: LoopState, now: float) -> None:
        """Ask the backend for the actuator's latest estimate when a poll is due."""
        if self.estimates is None or lp.estimate_job is not None or now < lp.next_estimate_at:
            return
        lp.next_estimate_at = now + self.config.estimate_poll_s
        source, aid = self.estimates, lp.name
        if self.config.design_from == "loop-tests":
            lp.estimate_job = self.jobs.submit(lambda: source.latest_loop_estimate(aid))
        else:
            lp.estimate_job = self.jobs.submit(lambda: source.latest_estimate(aid))

    def collect(self, lp: LoopState) -> str | None:
        """Take a finished design (and start one from a new estimate); returns an event to show."""
        said = None
        if lp.design_job is not None and lp.design_job.done():
            job, lp.design_job = lp.design_job, None
            try:
                design, source = job.result()
            except Exception as exc:  # a design that cannot be made: keep what runs
                log.warning(
                    "cannot design the loop of %s: %s; it keeps its %s design", lp.name, exc, lp.design_from
                )
                if lp.refusing is not None:
                    lp.refused = lp.refusing
                if lp.state == "designing":
                    lp.state = "off"
                return None
            said = self._apply(lp, design, source)
        if lp.estimate_job is not None and lp.estimate_job.done():
            ejob, lp.estimate_job = lp.estimate_job, None
            try:
                estimate = ejob.result()
            except Exception as exc:
                log.debug("cannot fetch the estimate of %s: %s", lp.name, exc)
                return said
            fresh = estimate is not None and estimate.test_uid not in (lp.design_from, lp.refused)
            if estimate is not None and fresh and lp.design_job is None:
                ident = lp.ident
                lp.refusing = estimate.test_uid
                lp.design_job = self.jobs.submit(
                    lambda: (self.designs.from_estimate(ident, estimate), estimate.test_uid)
                )
        return said

    def _apply(self, lp: LoopState, design: LoopDesign, source: str) -> str | None:
        old = lp.design_from
        lp.design, lp.design_from = design, source
        if lp.step is None:
            lp.step = ControlStep(design, accommodate=self.config.accommodate, demand_delay=1)
        else:
            lp.step.redesign(design)
        said = None
        if source != "nameplate":
            p = design.params
            g = design.pip
            log.info(
                "%s: loop re-designed from test %s (was %s): R %.3g ohm, L %.3g H, D %.3g, J %.3g, "
                "Kt %.3g; gains kw %.3g kx %.3g ki %.3g",
                lp.name,
                source,
                old,
                p.R,
                p.L,
                p.D,
                p.J,
                p.Kt,
                g.k_w,
                g.k_x,
                g.k_i,
            )
            said = f"re-designed from test {source}"
        if lp.state == "designing":
            lp.state = "off"  # the service engages it at its next tick if the node is still free
        return said
