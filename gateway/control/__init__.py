"""The live position loop over CAN: one `actuator.control.loop.ControlStep` per closed-loop actuator.

- ``loops``: `LiveLoops`, the loops of one gateway, driven by the service's frames and ticks;
- ``config``: `LoopConfig`, `HealthLimits`, `parse_selection`, and what the loops talk to
  (`EstimateSource`, `Estimate`, `LoopView`);
- ``designs``: the loop designs, from the nameplate or from an accepted estimate;
- ``redesign``: `Redesigns`, which design each loop runs: the design jobs and the estimate polls;
- ``timing``: `LoopTiming`, `TimingSummary` and `DeadlineHealth`;
- ``state``: `LoopState`, one actuator's loop between two feedbacks;
- ``loop_test``: the closed-loop identification test that runs on a loop (`LoopTestPlan`, `LoopTestRun`).

The gateway closes the loop the way the paper does: the node's drive runs its own fast current
loop, the gateway sends it a current demand. Each Feedback frame (current, speed, position at the
node's control rate) is answered at once with a ControlDemand whose counter echoes the feedback's;
the drive latches a demand at its next sample, so the loop is designed with one sample of demand
delay (`ControlStep(demand_delay=1)`).

What `LiveLoops` does for each actuator it controls:

* **Engage** when the service says the node is free (off, at rest, no test due): design the loop
  (from the backend's latest accepted estimate when there is one, else from the nameplate: the
  reference actuator with the node's own constants and limits), send a first demand of 0 A, then
  follow the feedback. The demand first returns the actuator to ``home`` at ``return_speed``
  (a perturbation test leaves it about a centimetre away), then runs the position profile.
* **Release** for a perturbation test (the service asks): demand Off; the node coasts to rest and
  the test runs; the loop engages again afterwards.
* **Re-design** when the backend's latest accepted estimate changes (polled every
  ``estimate_poll_s``): gains and observers from the estimate (`design_from_estimate`), bumpless.
  Designs are computed as jobs, off the loop's thread: one takes about 20 ms.
* **Time** every step: the period between feedback frames, the lateness of the demand (send time
  minus the feedback's reception time) and the compute time. A demand misses its deadline when it
  leaves more than one control period after its feedback, or after the next feedback arrived.
  Figures go to the log every ``report_every_s`` and, per step, to the Rerun view.
* **Stop** a loop whose feedback stops for ``feedback_timeout_s`` (the node went silent or turned
  its drive off on a demand time-out), and engage it again when the node is free.
* **Ride out stalls.** After a stall only the newest feedback of a node gets a demand (the others
  still step the observers and the law); the observers are always told the demand that really
  acted; a jump of the drive's sample counter (frames lost, or the watchdog had the drive off)
  restarts the observers and the law bumplessly from the readings, the profile going on.
* **Degrade** when it cannot keep its period (`DeadlineHealth`, `HealthLimits`: too many missed
  deadlines over the last 200 samples, or one feedback that waited over 50 ms): logged once, FDIA
  decisions suspended (no flag raised or cleared: irregular samples are no evidence against a
  sensor), and every feedback answered with 0 V in voltage mode, the drive's own short-circuit
  brake, which needs no timing and keeps the feedback coming. Once the period has been kept for
  the recovery window (500 samples), the observers and the law restart from the readings and the
  demand returns home from where the actuator stopped.

Public names: ``__all__`` below, importable from ``gateway.control``.
"""

from gateway.control.config import (
    Estimate,
    EstimateSource,
    HealthLimits,
    LoopConfig,
    LoopView,
    parse_selection,
)
from gateway.control.designs import LoopDesigns
from gateway.control.loop_test import LoopTestPlan, LoopTestRun, force_per_unit
from gateway.control.loops import SELECTION_GRACE_S, LiveLoops
from gateway.control.state import LoopState
from gateway.control.timing import LATENESS_BIN_S, LATENESS_BINS, DeadlineHealth, LoopTiming, TimingSummary

__all__ = [
    "LATENESS_BINS",
    "LATENESS_BIN_S",
    "SELECTION_GRACE_S",
    "DeadlineHealth",
    "Estimate",
    "EstimateSource",
    "HealthLimits",
    "LiveLoops",
    "LoopConfig",
    "LoopDesigns",
    "LoopState",
    "LoopTestPlan",
    "LoopTestRun",
    "LoopTiming",
    "LoopView",
    "TimingSummary",
    "force_per_unit",
    "parse_selection",
]
