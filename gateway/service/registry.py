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

__all__ = ["check_registry", "constants_of", "look_up_or_register", "registry_result"]

log = logging.getLogger("gateway")


def look_up_or_register(
    backend: Backend,
    actuator_id: str,
    name: str,
    constants: dict[str, float],
    known: dict[str, float],
    compare: bool = True,
) -> tuple[str, str]:
    """Look an actuator up at the backend; register it when new. Runs as a job.

    Returns ``(kind, detail)``: ``known``; ``mismatch`` (registered with other constants, said in
    ``detail``; only with ``compare``); ``registered``; ``new`` (the key may not register: its
    first upload does); ``lookup_failed`` or ``register_failed`` with the backend's reason.
    Both gateway profiles (DBC and CiA 402) go through here.
    """
    r = backend.get_actuator(actuator_id)
    if r.status_code == 200:
        mismatch = _constants_mismatch(constants, r.json().get("constants") or {}) if compare else None
        return ("mismatch", mismatch) if mismatch else ("known", "")
    if r.status_code != 404:
        return "lookup_failed", problem_detail(r)
    body: dict[str, Any] = {"actuator_id": actuator_id, "name": name, "constants": constants}
    if known:
        body["known"] = known
    r = backend.register_actuator(body)
    if r.status_code == 201:
        return "registered", ""
    if r.status_code == 409:
        return "known", ""
    if r.status_code == 403:
        return "new", ""
    return "register_failed", problem_detail(r)


def constants_of(ident: Any) -> dict[str, float]:
    """The registry's constants of a node or drive identity (its ``constants``)."""
    c = ident.constants
    return {"amplifier_gain": c.amplifier_gain, "gear_ratio": c.gear_ratio, "screw_lead_m": c.screw_lead_m}


def check_registry(backend: Backend, ident: NodeIdentity) -> str:
    """Look the node's actuator up; register it when new. Runs as a job; returns the outcome
    (``kind`` or ``kind:detail`` of `look_up_or_register`, a failure as ``error:detail``)."""
    kind, detail = look_up_or_register(
        backend, ident.actuator_id, f"serial {ident.serial_number}", constants_of(ident), ident.known
    )
    if kind in ("lookup_failed", "register_failed"):
        kind = "error"
    return f"{kind}:{detail}" if detail else kind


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


def _constants_mismatch(ours: dict[str, float], registered: dict[str, Any]) -> str | None:
    diffs = []
    for key, value in ours.items():
        theirs = registered.get(key)
        if isinstance(theirs, int | float) and abs(float(theirs) - value) > 1e-9 * max(abs(value), 1.0):
            diffs.append(f"{key} {value:g} on the node, {float(theirs):g} registered")
    return "; ".join(diffs) or None
