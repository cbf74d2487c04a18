"""The registry for the cia402 profile: a found actuator is looked up, and registered when new.

As on the DBC profile: an actuator already registered is never changed; a key that may not
register leaves it to the first upload (the backend lets gateway keys register that way).
"""

from __future__ import annotations

from gateway.cia402.identity import DriveIdentity
from gateway.service.registry import constants_of, look_up_or_register
from gateway.service.uploader import Backend

__all__ = ["FAILED", "check_registry"]


FAILED = ("lookup_failed", "register_failed")
"""The outcomes of `check_registry` after which the check is made again later."""


def check_registry(backend: Backend, ident: DriveIdentity) -> tuple[str, str]:
    """Look the actuator up; register it when new. Runs as a job; returns what happened: the kind
    of `look_up_or_register` (one of `FAILED`: ask again later) and a line for the log."""
    name = f"{ident.vendor.name}, serial {ident.serial_number}"
    kind, detail = look_up_or_register(
        backend, ident.actuator_id, name, constants_of(ident), ident.known, compare=False
    )
    return kind, {
        "registered": "registered at the backend",
        "new": "new to the backend: its first upload registers it",
        "lookup_failed": f"cannot check it at the backend: {detail}",
        "register_failed": f"cannot register it: {detail}",
    }.get(kind, "known")
