"""The backend's registry, seen from the gateway: a found actuator is looked up, and registered
when new; an actuator already registered is never changed, and constants that disagree are
reported (`check_registry`, run as a job; `registry_result`, back on the service's thread).
"""

from __future__ import annotations

import logging
from concurrent.futures import Future
from typing import Any

from gateway.can import NodeIdentity
from gateway.service.state import NodeState
from gateway.service.uploader import Backend, BackendUnavailableError, problem_detail

__all__ = ["check_registry", "registry_result"]

log = logging.getLogger("gateway")


def check_registry(backend: Backend, ident: NodeIdentity) -> str:
    """Look the actuator up; register it when new. Runs as a job; returns the outcome."""
    r = backend.get_actuator(ident.actuator_id)
    if r.status_code == 200:
        mismatch = _constants_mismatch(ident, r.json().get("constants") or {})
        return f"mismatch:{mismatch}" if mismatch else "known"
    if r.status_code != 404:
        return f"error:{problem_detail(r)}"
    c = ident.constants
    body: dict[str, Any] = {
        "actuator_id": ident.actuator_id,
        "name": f"serial {ident.serial_number}",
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
        return "registered"
    if r.status_code == 409:
        return "known"
    if r.status_code == 403:
        return "new"
    return f"error:{problem_detail(r)}"


def registry_result(st: NodeState, fut: Future[str]) -> None:
    """Take a registry check's outcome into the node's state, and say it in the log."""
    try:
        outcome = fut.result()
    except BackendUnavailableError as exc:
        st.registry = "unchecked"  # look again on a later tick
        log.debug("cannot look up %s: %s", st.name, exc)
        return
    kind, _, detail = outcome.partition(":")
    st.registry = {"registered": "known", "error": "unchecked"}.get(kind, kind)
    if kind == "registered":
        log.info("registered %s at the backend", st.name)
    elif kind == "new":
        log.info("%s is new to the backend: its first upload registers it", st.name)
    elif kind == "mismatch":
        log.warning(
            "%s is registered with other constants (%s); its tests will be refused until the node "
            "or the registry is corrected: the gateway never changes a registered actuator",
            st.name,
            detail,
        )
    elif kind == "error":
        log.warning("cannot check %s at the backend: %s", st.name, detail)


def _constants_mismatch(ident: NodeIdentity, registered: dict[str, Any]) -> str | None:
    c = ident.constants
    ours = {"amplifier_gain": c.amplifier_gain, "gear_ratio": c.gear_ratio, "screw_lead_m": c.screw_lead_m}
    diffs = []
    for key, value in ours.items():
        theirs = registered.get(key)
        if isinstance(theirs, int | float) and abs(float(theirs) - value) > 1e-9 * max(abs(value), 1.0):
            diffs.append(f"{key} {value:g} on the node, {float(theirs):g} registered")
    return "; ".join(diffs) or None
