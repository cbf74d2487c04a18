"""A test rig for the gateway: simulated nodes and the service on virtual buses, simulated time.

The nodes and the gateway sit on two virtual channels joined by a `Bridge`, so that frames can be
lost, repeated or reordered on their way (``tamper``), as on a faulty bus. Everything runs on a
`SimClock`; nothing sleeps. `backend` starts the real backend (uvicorn on a loopback port, SQLite
in the test's directory, analysis in threads) with one key per role.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import httpx
import pytest

from backend.auth import create_key
from backend.config import Settings
from backend.server_thread import ServerThread
from db.migrate import upgrade
from db.session import make_engine, make_sessionmaker
from gateway.app import Gateway, GatewayPlan
from gateway.can import TestPlan
from gateway.can import protocol as wire
from gateway.can.protocol import Protocol
from gateway.clock import SimClock
from gateway.service import ServiceConfig
from gateway.service.uploader import Backend
from gateway.settings import GatewaySettings
from gateway.sim import NodeConfig

_channels = itertools.count()

Tamper = Callable[[can.Message, wire.Decoded | None], list[can.Message]]


def unique_channel(prefix: str = "t") -> str:
    """A virtual channel no other test uses."""
    return f"{prefix}-{next(_channels)}-{random.getrandbits(32):08x}"


class Bridge:
    """Joins the nodes' channel and the gateway's, passing frames through ``up`` and ``down``."""

    def __init__(self, nodes_channel: str, gateway_channel: str, proto: Protocol) -> None:
        self.a = can.Bus(interface="virtual", channel=nodes_channel, preserve_timestamps=True)
        self.b = can.Bus(interface="virtual", channel=gateway_channel, preserve_timestamps=True)
        self.proto = proto
        self.up: Tamper | None = None  # node -> gateway
        self.down: Tamper | None = None  # gateway -> node

    def pump(self) -> None:
        for src, dst, tamper in ((self.a, self.b, self.up), (self.b, self.a, self.down)):
            while (msg := src.recv(timeout=0.0)) is not None:
                out = [msg] if tamper is None else tamper(msg, _decode(self.proto, msg))
                for m in out:
                    dst.send(m)

    def shutdown(self) -> None:
        self.a.shutdown()
        self.b.shutdown()


def _decode(proto: Protocol, msg: can.Message) -> wire.Decoded | None:
    try:
        return proto.decode(msg)
    except wire.FrameError:
        return None


class Rig:
    """Nodes, bridge and gateway service on simulated time.

    Parameters
    ----------
    tmp : Path
        The spool lives in ``tmp / "spool"``.
    nodes : list of NodeConfig
        The simulated actuators.
    config : ServiceConfig
        The gateway's behaviour.
    backend : Backend, optional
        Where to upload (None: spool only).
    seed : int
        Seed of the service's random draws.
    """

    def __init__(
        self,
        tmp: Path,
        nodes: list[NodeConfig],
        config: ServiceConfig | None = None,
        backend: Backend | None = None,
        seed: int = 0,
        spool_dir: Path | None = None,
    ) -> None:
        self.clock = SimClock()
        na, gb = unique_channel("nodes"), unique_channel("gw")
        node_bus = can.Bus(interface="virtual", channel=na, preserve_timestamps=True)
        gw_bus = can.Bus(interface="virtual", channel=gb, preserve_timestamps=True)
        self.sent: list[can.Message] = []
        # the product's composition root, with a bridge between the nodes and the gateway
        self.gateway = Gateway(
            GatewaySettings(spool_dir=spool_dir or tmp / "spool"),
            GatewayPlan(
                service=config or ServiceConfig(plan=TestPlan(duration_s=1.0)),
                fleet=nodes,
                sim_time=True,
                seed=seed,
            ),
            clock=self.clock,
            backend=backend,
            buses=(gw_bus, node_bus),
            tap=self.sent.append,
            epoch_frames=False,
        )
        self.proto = self.gateway.proto
        self.node_bus, self.gw_bus = node_bus, gw_bus
        self.bridge = Bridge(na, gb, self.proto)
        self.nodes = {n.node_id: n for n in self.gateway.nodes}
        assert self.gateway.host is not None
        self.host = self.gateway.host
        self.spool = self.gateway.spool
        self.service = self.gateway.service
        self.max_running = 0

    def step(self, dt: float = 0.002) -> None:
        self.clock.advance(dt)
        self.host.poll(self.clock.monotonic())
        self.bridge.pump()
        frames = []
        while (msg := self.gw_bus.recv(timeout=0.0)) is not None:
            frames.append(msg)
        self.service.tick(frames)
        self.bridge.pump()
        running = sum(1 for s in self.service.nodes.values() if s.capture is not None)
        self.max_running = max(self.max_running, running)

    def run(self, seconds: float, until: Callable[[], bool] | None = None, dt: float = 0.002) -> float:
        """Run for ``seconds`` of simulated time, or until ``until()``; returns the time taken."""
        t0 = self.clock.monotonic()
        while self.clock.monotonic() - t0 < seconds:
            self.step(dt)
            if until is not None and until():
                break
        return self.clock.monotonic() - t0

    def close(self) -> None:
        self.gateway.close()
        for bus in (self.node_bus, self.gw_bus):
            bus.shutdown()
        self.bridge.shutdown()


@pytest.fixture
def rig_factory(tmp_path: Path) -> Iterator[Callable[..., Rig]]:
    rigs: list[Rig] = []

    def make(nodes: list[NodeConfig], **kw: Any) -> Rig:
        r = Rig(tmp_path, nodes, **kw)
        rigs.append(r)
        return r

    yield make
    for r in rigs:
        r.close()


@dataclass
class LiveBackend:
    """A running backend and one key per role."""

    url: str
    keys: dict[str, str]
    settings: Settings

    def client(self, role: str) -> httpx.Client:
        return httpx.Client(
            base_url=f"{self.url}/api/v1", headers={"Authorization": f"Bearer {self.keys[role]}"}, timeout=60
        )

    def gateway(self) -> Backend:
        return Backend(self.url, self.keys["gateway"])

    def count_tests(self) -> int:
        with self.client("viewer") as c:
            return sum(a["tests_count"] for a in c.get("/actuators", params={"limit": 500}).json()["data"])


def make_backend_db(tmp: Path) -> tuple[Settings, dict[str, str]]:
    """A migrated SQLite database with one key per role."""
    url = f"sqlite:///{tmp / 'ema.db'}"
    engine = make_engine(url)
    upgrade(engine)
    with make_sessionmaker(engine)() as session:
        keys = {r: create_key(session, r) for r in ("viewer", "maintainer", "gateway", "admin")}
        session.commit()
    engine.dispose()
    return Settings(data_dir=tmp, database_url=url, analysis_workers=0, webhook_process=False), keys


@pytest.fixture
def backend(tmp_path: Path) -> Iterator[LiveBackend]:
    settings, keys = make_backend_db(tmp_path)
    with ServerThread(settings) as url:
        yield LiveBackend(url, keys, settings)


def quiet_node(node_id: int, serial: int | None = None, **kw: Any) -> NodeConfig:
    """A node with exact sensors (an oracle: readings equal the truth)."""
    return NodeConfig(node_id=node_id, serial_number=serial or node_id + 1, noise=None, **kw)
