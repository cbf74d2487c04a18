"""Several simulated nodes on one python-can bus, as one simulator box on a real bus would be
(`NodeHost`): it polls them on the caller's clock and carries their frames.
"""

from __future__ import annotations

from typing import Any

import can

from gateway.can import protocol as wire
from gateway.can.protocol import Protocol
from gateway.sim.node import SimulatedNode

__all__ = ["NodeHost"]


class NodeHost:
    """Several simulated nodes on one bus: frames from the bus go to their node, frames out in time order.

    Parameters
    ----------
    bus : can.BusABC
        The bus (in tests a ``virtual`` one).
    nodes : list of SimulatedNode
        Distinct node ids.
    protocol : Protocol
        For decoding the gateway's frames.
    epoch_offset : float
        Added to the nodes' times to stamp their frames [s]: the UNIX time of time 0 when the
        nodes run on simulated time, so that logs carry calendar times.
    """

    def __init__(
        self, bus: can.BusABC, nodes: list[SimulatedNode], protocol: Protocol, epoch_offset: float = 0.0
    ) -> None:
        ids = [n.node_id for n in nodes]
        if len(set(ids)) != len(ids):
            raise ValueError(f"node ids must be distinct, got {ids}")
        self.bus = bus
        self.nodes = {n.node_id: n for n in nodes}
        self.proto = protocol
        self.epoch_offset = epoch_offset
        self.frames_sent = 0

    def poll(self, now: float) -> int:
        """Deliver the bus's frames, run every node to ``now`` [s], send their frames; returns how many."""
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self._dispatch(msg)
        out: list[can.Message] = []
        for node in self.nodes.values():
            out.extend(node.advance(now))
        out.sort(key=lambda m: m.timestamp)  # stable: each node's own order is kept
        for msg in out:
            msg.timestamp += self.epoch_offset
            self.bus.send(msg)
        self.frames_sent += len(out)
        return len(out)

    def next_event(self) -> float:
        """When the next node has something to do [s]: a run loop may sleep until then."""
        return min((n.next_event() for n in self.nodes.values()), default=float("inf"))

    def _dispatch(self, msg: can.Message) -> None:
        try:
            frame = self.proto.decode(msg)
        except wire.FrameError:
            return  # a node ignores what it cannot decode, as a real one would
        if frame is None:
            return
        targets: Any = self.nodes.values() if frame.node is None else [self.nodes.get(frame.node)]
        for node in targets:
            if node is not None:
                node.receive(frame)
