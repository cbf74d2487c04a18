"""The registry for the cia402 profile: a found actuator is looked up, and registered when new.

As on the DBC profile: an actuator already registered is never changed; a key that may not
register leaves it to the first upload (the backend lets gateway keys register that way).
"""

from __future__ import annotations

from typing import Any

from gateway.cia402.identity import DriveIdentity
from gateway.service.uploader import Backend, problem_detail

__all__ = ["check_registry"]


def check_registry(backend: Backend, ident: DriveIdentity) -> str:
    """Look the actuator up; register it when new. Runs as a job; returns what happened."""
    r = backend.get_actuator(ident.actuator_id)
    if r.status_code == 200:
        return "known"
    if r.status_code != 404:
        return f"cannot check it at the backend: {problem_detail(r)}"
    c = ident.constants
    body: dict[str, Any] = {
        "actuator_id": ident.actuator_id,
        "name": f"{ident.vendor.name}, serial {ident.serial_number}",
        "constants": {
            "amplifier_gain": c.amplifier_gain,
            "gear_ratio": c.gear_ratio,
            "screw_lead_m": c.screw_lead_m,
        },
    }
    if ident.known:
        body["known"] = ident.known
    r = backend.register_actuator(body)
    if r.status_code == 201:
        return "registered at the backend"
    if r.status_code in (403, 409):
        return "known" if r.status_code == 409 else "new to the backend: its first upload registers it"
    return f"cannot register it: {problem_detail(r)}"
