"""How the gateway behaves on a CiA 402 bus (`gateway.cia402.service.Cia402Service`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from gateway.cia402.drive_config import DriveConfig
from gateway.cia402.drive_test import CiaPlan
from gateway.cia402.vendors import Vendor, load_vendors

__all__ = ["Cia402Config"]


@dataclass(frozen=True)
class Cia402Config:
    """How the gateway behaves on a CiA 402 bus.

    Parameters
    ----------
    plan : CiaPlan
        The test (its seed is drawn anew for every test).
    test_every_s : float or None
        Interval of scheduled tests per drive [s]; None: none (``--once`` tests each once).
    max_parallel : int
        Tests at once (one SYNC for all).
    max_attempts : int
        Attempts per test before it is recorded as failed.
    retry_after_s : float
        Wait between attempts [s].
    lockstep : bool
        The SYNC cycle in lock-step (simulated drives: simulated time, ``--sim-time``).
    eds : Path or None
        The drives' EDS (default ``gateway/ema-drive.eds``).
    vendors : list of Vendor
        The vendor table.
    drive_config : DriveConfig
        The per-actuator config file.
    sdo_timeout_s : float
        SDO response time-out [s].
    request_poll_s : float
        Period of polling the backend for test requests [s].
    can_log_dir : Path or None
        Save each test's raw frames here (None: do not).
    can_log_format : {"blf", "asc"}
        Format of those logs.
    """

    plan: CiaPlan = field(default_factory=CiaPlan)
    test_every_s: float | None = 24 * 3600.0
    max_parallel: int = 4
    max_attempts: int = 3
    retry_after_s: float = 1.0
    lockstep: bool = False
    eds: Path | None = None
    vendors: list[Vendor] = field(default_factory=load_vendors)
    drive_config: DriveConfig = field(default_factory=DriveConfig)
    sdo_timeout_s: float = 1.0
    request_poll_s: float = 5.0
    can_log_dir: Path | None = None
    can_log_format: str = "blf"
