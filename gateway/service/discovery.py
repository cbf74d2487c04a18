"""How the gateway service meets the nodes: heartbeats, identities, refusals, malformed frames.

A node heard without its identity is asked for it (GatewayHeartbeat.IdentifyRequest); with
Identity and Constants (and KnownParameters from protocol version 2) it is *found*. A node
whose identity breaks the protocol's rules is found but *refused*: said once in the log and in
``failures.jsonl``, never tested, registered or controlled.
"""

from __future__ import annotations

import logging

import can

from gateway.can import NodeIdentity
from gateway.can import protocol as wire
from gateway.service.base import ServiceBase
from gateway.service.state import NodeState

__all__ = ["Discovery"]

log = logging.getLogger("gateway")


class Discovery(ServiceBase):
    """The nodes on the bus as the gateway learns them (a part of `GatewayService`)."""

    def _malformed(self, msg: can.Message, exc: wire.FrameError) -> None:
        """A frame with a protocol id that cannot be decoded: it spoils what needs it, only that.

        A TestData or TestEnd frame of a node under test spoils its test (retried); any other
        (a heartbeat, an identity frame, feedback) is dropped and said once per node and kind
        until that kind decodes again: the node's next good frame of that kind takes its place.
        """
        if exc.node is None or exc.kind is None:
            log.debug("dropped a malformed broadcast frame: %s", exc)
            return
        st = self.nodes.setdefault(exc.node, NodeState(exc.node))
        if exc.kind in ("TestData", "TestEnd"):
            if st.capture is not None:
                st.capture.on_malformed(msg, str(exc))
            return
        if exc.kind not in st.malformed:
            st.malformed.add(exc.kind)
            log.warning("%s: %s; dropped", st.name, exc)

    def _heard(self, st: NodeState, hb: wire.Heartbeat, now: float) -> None:
        st.malformed.discard("Heartbeat")
        st.heartbeat = hb
        st.heard_at = now
        if st.silent:
            st.silent = False
            log.info("%s is back on the bus", st.name)
        if st.identity is None and now >= self._next_identify:
            self._identify(now)

    def _identity_frame(
        self,
        st: NodeState,
        p: wire.Identity | wire.Constants | wire.KnownParameters,
        msg: can.Message,
        now: float,
    ) -> None:
        st.malformed.discard(p.KIND)
        st.ident_frames[p.KIND] = (p, msg)
        parts = {kind: frame for kind, (frame, _) in st.ident_frames.items()}
        ident = NodeIdentity.from_parts(st.node_id, parts, self.proto)
        if ident is None or ident == st.identity:
            return
        if st.identity is not None and ident.actuator_id != st.identity.actuator_id:
            log.warning(
                "node %d now reports %s (was %s)", st.node_id, ident.actuator_id, st.identity.actuator_id
            )
        st.identity = ident
        st.registry = "unchecked"
        st.heard_at = max(st.heard_at, now)
        if ident.refused is not None:
            self._refuse(st, ident.refused)
            return
        c = ident.constants
        log.info(
            "found %s: Ag %g, N %g, lead %g mm; supply %g V, current limit %g A%s",
            st.name,
            c.amplifier_gain,
            c.gear_ratio,
            1e3 * c.screw_lead_m,
            ident.supply_v,
            ident.current_limit_a,
            "".join(f", known {k} {v:g}" for k, v in ident.known.items()),
        )
        if self.config.test_every_s is not None and not self.once:
            st.due_at = now + self.config.first_test_after_s

    def _refuse(self, st: NodeState, reason: str) -> None:
        """A node the gateway will not test: say so once (log and ``failures.jsonl``)."""
        st.due_at = st.due_at if self.once else None
        log.error("%s is not tested: %s", st.name, reason)
        if self.loops is not None and self.loops.holds(st.node_id):
            self.loops.release(st.node_id, "its identity breaks the protocol's rules")
        assert st.identity is not None
        entry = {
            "actuator_id": st.identity.actuator_id,
            "node_id": st.node_id,
            "at": self.clock.utcnow().isoformat(),
            "attempts": 0,
            "reason": reason,
            "requests": [],
        }
        try:
            self.spool.record_failure(entry)
        except OSError as exc:
            log.error("cannot write to the spool %s: %s", self.spool.dir, exc)
        st.failures += 1

    def _identify(self, now: float) -> None:
        self._try_emit(wire.GatewayHeartbeat(self._hb_counter, identify_request=1), None)
        self._hb_counter = (self._hb_counter + 1) % 256
        self._next_identify = now + min(1.0, self.config.identify_every_s)

    def _gateway_heartbeat(self, now: float) -> None:
        if now < self._next_hb:
            return
        identify = now >= self._next_identify
        self._try_emit(wire.GatewayHeartbeat(self._hb_counter, identify_request=int(identify)), None)
        self._hb_counter = (self._hb_counter + 1) % 256
        self._next_hb = now + 0.1
        if identify:
            self._next_identify = now + self.config.identify_every_s
