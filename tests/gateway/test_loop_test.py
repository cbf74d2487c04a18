"""The closed-loop identification test on the live loop (gateway.loop_test, gateway.loop_schedule).

Simulated nodes, the service with live loops, one virtual bus, simulated time (the rig of
`tests.gateway.test_live_loop`). Oracles: the plant's own load parameters as the loop sees them
through the node's 500 Hz current loop (`actuator.loop_experiment.effective_load_parameters`),
the plan's band, and what the backend stored.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

os.environ.setdefault("RERUN_ANALYTICS", "0")

import numpy as np
import pytest

from actuator.control.loop_experiment import effective_load_parameters
from actuator.identification import LOAD_PARAMETER_NAMES
from actuator.identification.records import identify_record
from actuator.model.params import REFERENCE, REFERENCE_CONSTANTS
from contract.loop_record import parse_loop_record
from gateway.control import Estimate, LoopConfig, LoopTestPlan, force_per_unit
from gateway.service import ServiceConfig
from gateway.service.loop_schedule import LoopSchedule
from gateway.sim.stories import Healthy
from tests.gateway.conftest import LiveBackend
from tests.gateway.test_live_loop import node, rigs  # noqa: F401  (the rig fixture)

PLAN = LoopTestPlan(duration_s=2.0, step_period_s=0.5)  # small: the bench has the long runs
SCHEDULE = LoopSchedule(plan=PLAN, every_s=60.0, first_after_s=0.5)
CONSTANTS = {"amplifier_gain": 1.0, "gear_ratio": 10.0, "screw_lead_m": 0.005}  # the simulated nodes'


def test_a_closed_loop_test_keeps_control_and_identifies_the_load(rigs: Any) -> None:  # noqa: F811
    plant = REFERENCE.scaled(J=1.2, D=1.3)
    rig = rigs([node(story=Healthy(plant))], service=ServiceConfig(test_every_s=None, loop_tests=SCHEDULE))
    sched = rig.service.loop_tests
    assert sched is not None
    rig.run(4.0, until=lambda: bool(sched.records or sched.failures))
    assert sched is not None and sched.failures == []
    assert len(sched.records) == 1
    rec = parse_loop_record(sched.records[0])
    texts = [t for _, t in rig.view.events]
    # the loop never let go: engaged once, no release, the node under control throughout
    assert sum(t.startswith("loop engaged") for t in texts) == 1
    assert not any("released" in t for t in texts)
    assert rig.loops.loops[0].state == "running"
    s = rec.signals
    assert len(s.x) == len(s.demand) == 2000 and rec.sample_rate_hz == 1000.0
    x, x_ref, u = (np.asarray(v, dtype=float) for v in (s.x, s.x_ref, s.demand))
    assert set(np.round(x_ref * 1e3, 9)) == {0.0, 2.0, -2.0}  # the steps about home, both ways
    assert np.max(np.abs(x)) < PLAN.band_m  # the band about home holds (muting + the loop)
    assert np.max(np.abs(u)) <= rig.loops.loops[0].ident.current_limit_a
    c = REFERENCE_CONSTANTS
    assert rec.axis.force_per_unit == pytest.approx(force_per_unit(rig.loops.loops[0].ident))
    assert rec.axis.gear_ratio == c.gear_ratio and rec.axis.screw_lead_m == c.screw_lead_m
    # the record identifies the plant as the loop sees it (through the drive's current loop)
    r = identify_record(rec)
    assert r.accepted, r.reasons
    truth = effective_load_parameters(plant)
    for k in ("mass_kg", "viscous_Ns_per_m"):
        assert abs(r.parameters[k] - truth[k]) < max(4.0 * r.std[k], 0.02 * truth[k]), k
    # spooled as ema.loop/1 (no backend here: it waits)
    items = rig.service.spool.pending()
    assert [i.kind for i in items] == ["loop"] and items[0].key == str(rec.test_uid)


def test_a_loop_test_is_aborted_when_a_perturbation_test_takes_the_actuator(rigs: Any) -> None:  # noqa: F811
    from gateway.can import TestPlan

    service = ServiceConfig(
        plan=TestPlan(duration_s=1.0), test_every_s=60.0, first_test_after_s=1.5, loop_tests=SCHEDULE
    )
    rig = rigs([node()], service=service)
    sched = rig.service.loop_tests
    assert sched is not None
    rig.run(5.0, until=lambda: bool(rig.service.records))
    assert sched is not None and sched.records == []
    assert len(sched.failures) == 1 and "the loop stopped" in sched.failures[0][1]
    assert len(rig.service.records) == 1  # the perturbation test ran
    failures = rig.service.spool.failures()
    assert failures[0]["kind"] == "loop" and failures[0]["actuator_id"] == "EMA-0001"


def test_the_loop_record_is_uploaded_and_stored(rigs: Any, backend: LiveBackend, tmp_path: Path) -> None:  # noqa: F811
    rig = rigs(
        [node()],
        service=ServiceConfig(test_every_s=None, loop_tests=SCHEDULE),
        backend=backend.gateway(),
    )
    sched = rig.service.loop_tests
    assert sched is not None
    rig.run(4.0, until=lambda: bool(sched.records or sched.failures))
    assert sched is not None and len(sched.records) == 1
    uid = sched.records[0]["test_uid"]
    rig.service.drain_now()
    assert rig.service.spool.pending() == []
    with backend.client("viewer") as c:
        stored = c.get(f"/loop-tests/{uid}").json()
    assert stored["accepted"], stored["reasons"]
    truth = effective_load_parameters(REFERENCE)
    assert set(stored["parameters"]) == set(LOAD_PARAMETER_NAMES)
    assert stored["parameters"]["mass_kg"] == pytest.approx(truth["mass_kg"], rel=0.03)
    assert json.dumps(stored)  # plain JSON


def test_a_plan_that_cannot_work_is_refused_with_its_reason() -> None:
    with pytest.raises(ValueError, match="shorter than one step cycle"):
        LoopTestPlan(duration_s=2.0).check(1000.0)
    with pytest.raises(ValueError, match="Nyquist"):
        LoopTestPlan(noise_bandwidth_hz=600.0).check(1000.0)
    with pytest.raises(ValueError, match="must be wider than its steps"):
        LoopTestPlan(band_m=0.002).check(1000.0)


class LoopModels:
    """An estimate source with one closed-loop identification (`Backend.latest_loop_estimate`)."""

    def __init__(self, estimate: Estimate) -> None:
        self.estimate = estimate
        self.asked = 0

    def latest_estimate(self, actuator_id: str) -> Estimate | None:
        raise AssertionError("a loop designed from loop tests never asks for the perturbation tests")

    def latest_loop_estimate(self, actuator_id: str) -> Estimate | None:
        self.asked += 1
        return self.estimate


def test_the_live_loop_redesigns_from_the_closed_loop_model(rigs: Any) -> None:  # noqa: F811
    plant = REFERENCE.scaled(J=1.3, D=1.2)
    load = effective_load_parameters(plant)
    std = {k: 1e-3 * abs(v) + 1e-6 for k, v in load.items()}
    fpu = REFERENCE.Kt * 2 * math.pi * REFERENCE_CONSTANTS.gear_ratio / REFERENCE_CONSTANTS.screw_lead_m
    source = LoopModels(Estimate("loop-uid", {}, {}, load, std, fpu))
    rig = rigs([node(story=Healthy(plant))], config=LoopConfig(design_from="loop-tests"), estimates=source)
    rig.run(1.5)
    lp = rig.loops.loops[0]
    assert source.asked >= 1 and lp.design_from == "loop-uid"
    assert lp.design is not None
    r = 2 * math.pi * REFERENCE_CONSTANTS.gear_ratio / REFERENCE_CONSTANTS.screw_lead_m
    assert lp.design.params.J == pytest.approx(load["mass_kg"] / r**2, rel=1e-12)
    assert lp.design.params.D == pytest.approx(plant.D, rel=1e-12)
    assert lp.design.params.Kt == pytest.approx(REFERENCE.Kt, rel=1e-12)
    assert lp.design.params.R == REFERENCE.R  # not identified in closed loop: the nameplate's
    assert any("re-designed from test loop-uid" in t for _, t in rig.view.events)
    assert rig.loops.loops[0].state == "running"


def test_a_requested_loop_test_is_claimed_run_uploaded_and_answered(
    rigs: Any,  # noqa: F811
    backend: LiveBackend,
) -> None:
    """A maintainer asks for a closed-loop test (kind loop); the gateway claims it, runs it on the
    live loop (no schedule: requests only), uploads the ema.loop/1 record and answers done; an
    actuator it does not run closed loop gets a failed answer with the reason."""
    with backend.client("maintainer") as m:
        for aid in ("EMA-0001", "EMA-0002"):
            assert m.post("/actuators", json={"actuator_id": aid, "constants": CONSTANTS}).status_code == 201
        rid = m.post("/actuators/EMA-0001/test-requests", params={"kind": "loop"}).json()["request_id"]
        other = m.post("/actuators/EMA-0002/test-requests", params={"kind": "loop"}).json()["request_id"]
    rig = rigs(
        [node(0), node(1)],
        config=LoopConfig(select=("EMA-0001",)),
        service=ServiceConfig(
            test_every_s=None, request_poll_s=0.5, loop_tests=LoopSchedule(plan=PLAN, every_s=None)
        ),
        backend=backend.gateway(),
    )
    sched = rig.service.loop_tests
    assert sched is not None
    rig.run(6.0, until=lambda: bool(sched.records or sched.failures))
    assert sched.failures == [] and len(sched.records) == 1
    uid = sched.records[0]["test_uid"]
    rig.service.drain_now()
    assert rig.service.spool.pending() == []
    with backend.client("maintainer") as m:
        answered = {
            r["request_id"]: r for r in m.get("/test-requests", params={"kind": "loop"}).json()["data"]
        }
        stored = m.get(f"/loop-tests/{uid}").json()
    assert (answered[rid]["state"], answered[rid]["test_uid"]) == ("done", uid)
    assert answered[other]["state"] == "failed"
    assert "not under closed-loop control on this gateway" in answered[other]["detail"]
    assert stored["accepted"], stored["reasons"]
    assert stored["actuator_id"] == "EMA-0001"
    assert rig.service.records == [], "no perturbation test was run for a closed-loop request"
    texts = [t for _, t in rig.view.events]
    assert not any("released" in t for t in texts), "the loop kept control throughout"


def test_a_requested_loop_test_that_aborts_is_answered_failed(rigs: Any, backend: LiveBackend) -> None:  # noqa: F811
    """The loop test aborts (a perturbation test takes the actuator): the request fails with the reason."""
    from gateway.can import TestPlan

    with backend.client("maintainer") as m:
        assert (
            m.post("/actuators", json={"actuator_id": "EMA-0001", "constants": CONSTANTS}).status_code == 201
        )
        rid = m.post("/actuators/EMA-0001/test-requests", params={"kind": "loop"}).json()["request_id"]
    service = ServiceConfig(
        plan=TestPlan(duration_s=1.0),
        test_every_s=60.0,
        first_test_after_s=1.5,
        request_poll_s=0.5,
        loop_tests=LoopSchedule(plan=PLAN, every_s=None),
    )
    rig = rigs([node()], service=service, backend=backend.gateway())
    sched = rig.service.loop_tests
    assert sched is not None
    rig.run(6.0, until=lambda: bool(sched.records or sched.failures))
    assert sched.records == [] and len(sched.failures) == 1
    rig.service.drain_now()
    with backend.client("maintainer") as m:
        (req,) = m.get("/test-requests", params={"kind": "loop"}).json()["data"]
    assert req["request_id"] == rid and req["state"] == "failed"
    assert req["detail"].startswith("the closed-loop test failed: ") and sched.failures[0][1] in req["detail"]


def test_a_requested_loop_test_whose_loop_is_not_ready_in_time_is_answered_failed(
    rigs: Any,  # noqa: F811
    backend: LiveBackend,
) -> None:
    """The loop is not ready (still going home, slowly: 3 mm at 0.5 mm/s) within the wait:
    answered failed, and no test runs for it later."""
    with backend.client("maintainer") as m:
        assert (
            m.post("/actuators", json={"actuator_id": "EMA-0001", "constants": CONSTANTS}).status_code == 201
        )
        rid = m.post("/actuators/EMA-0001/test-requests", params={"kind": "loop"}).json()["request_id"]
    schedule = LoopSchedule(plan=PLAN, every_s=None, request_wait_s=0.01)
    rig = rigs(
        [node()],
        config=LoopConfig(home_m=0.003, return_speed_m_s=0.0005),
        service=ServiceConfig(test_every_s=None, request_poll_s=0.5, loop_tests=schedule),
        backend=backend.gateway(),
    )
    sched = rig.service.loop_tests
    assert sched is not None
    rig.run(4.0)
    assert sched.records == [] and sched.failures == [], "no test was started for an expired request"
    assert rig.loops.loops[0].state == "running", "the loop itself runs"
    rig.service.drain_now()
    with backend.client("maintainer") as m:
        (req,) = m.get("/test-requests", params={"kind": "loop"}).json()["data"]
    assert (req["request_id"], req["state"]) == (rid, "failed")
    assert "its live loop was not ready within 0.01 s" in req["detail"]
