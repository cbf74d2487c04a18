"""The rig of ``bench/live_loop.py``: its constants, the gateway it builds, and the gateway's log.

Four healthy reference actuators and the gateway on a python-can ``virtual`` bus, built by the
product's own composition root (`gateway.app.Gateway`) as ``ema gateway --simulate 4 --closed-loop
all`` builds them; the gateway's warnings are taken off the terminal and its FDIA flags counted.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from gateway.app import Gateway, GatewayPlan
from gateway.clock import SimClock
from gateway.control import LoopConfig
from gateway.observer import RunObserver
from gateway.service import ServiceConfig
from gateway.settings import GatewaySettings
from gateway.sim import NodeConfig

N_ACTUATORS = 4
DT = 1e-3  # the nodes' control period [s]
STALL_S = 2e-3  # a gap longer than this between two checkpoints of the loop is a stall [s]
GAP_S = 0.5e-3  # gaps longer than this are kept too: none of our work between checkpoints is as long [s]
GC_LONG_S = 0.25e-3  # garbage collections longer than this are kept, to tell them from stalls [s]
SETTLE_S = 0.2  # between the snapshot of the machine's CPU times (slow) and the measurement [s]
WARMUP_S = 1.0  # after the four loops run, before the measurement [s]


class LogCounter(logging.Handler):
    """Takes the gateway's log off the terminal; counts the FDIA flags it reports."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.flags = 0

    def emit(self, record: logging.LogRecord) -> None:
        if "sensor fault flagged" in record.getMessage():
            self.flags += 1


@contextmanager
def quiet_gateway_log(counter: LogCounter) -> Iterator[None]:
    """The gateway's warnings go to ``counter`` for the duration."""
    logger = logging.getLogger("gateway")
    saved = (logger.level, logger.propagate)
    logger.addHandler(counter)
    logger.setLevel(logging.WARNING)
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(counter)
        logger.setLevel(saved[0])
        logger.propagate = saved[1]


def build_gateway(
    channel: str,
    spool: Path,
    *,
    sim: bool = False,
    rerun: str = "off",
    spin: bool = False,
    seed: int = 0,
    loops: LoopConfig | None = None,
    clock: SimClock | None = None,
    observer: RunObserver | None = None,
    view: Any = None,
) -> Gateway:
    """The bench's gateway, built as ``ema gateway`` builds it (`gateway.app.Gateway`): four healthy
    reference actuators (node ids 0-3, noise seeds ``seed`` to ``seed + 3``) on a virtual bus, the
    live loops, no backend."""
    settings = GatewaySettings(can_interface="virtual", can_channel=channel, spool_dir=spool)
    fleet = tuple(NodeConfig(node_id=k, serial_number=k + 1, seed=seed + k) for k in range(N_ACTUATORS))
    plan = GatewayPlan(
        service=ServiceConfig(test_every_s=None),
        fleet=fleet,
        loops=loops or LoopConfig(),
        sim_time=sim,
        seed=seed,
        rerun=rerun,
        spin=spin,
        upload=False,
    )
    return Gateway(settings, plan, clock=clock, observer=observer, view=view)


def pct(n: float, d: float) -> float:
    """``n`` as a percentage of ``d`` [%], 0 when ``d`` is 0."""
    return 100.0 * n / d if d else 0.0
