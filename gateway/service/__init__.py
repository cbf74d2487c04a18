"""The gateway service: discovery, scheduling, capture, the spool and the upload to the backend.

- ``service``: `GatewayService`, one tick at a time, made of ``discovery`` (heartbeats,
  identities, refusals, malformed frames) and ``test_runs`` (the test schedule, captures, retries
  and failures) over ``base`` (the shared state, sending a frame), and the hand-over of a node
  between its live loop and its tests;
- ``backend_link``: its jobs at the backend (`BackendLink`): the spool's upload passes, the registry
  checks, the test requests polled and claimed, the live-loop report;
- ``state``: what the service is told (`ServiceConfig`) and knows of each node (`NodeState`);
- ``registry``: a found actuator looked up at the backend, registered when new, never changed;
- ``spool``: store and forward on disk (`Spool`, `atomic_write`);
- ``uploader``: the backend client (`Backend`) and the ordered, retried upload of the spool
  (`Uploader`, exponential backoff with jitter);
- ``loop_schedule``: when the closed-loop identification tests run on the live loops, and their
  records' way up (`LoopSchedule`, `LoopScheduler`).

Public names: ``__all__`` below, importable from ``gateway.service``.
"""

from gateway.service.backend_link import BackendLink
from gateway.service.loop_schedule import LoopSchedule, LoopScheduler
from gateway.service.registry import check_registry, registry_result
from gateway.service.service import GatewayService
from gateway.service.spool import Spool, SpoolCorruptError, SpoolItem, strict_json
from gateway.service.state import NodeState, ServiceConfig
from gateway.service.uploader import (
    Backend,
    BackendUnavailableError,
    Backoff,
    DrainReport,
    Uploader,
    retry_after,
)

__all__ = [
    "Backend",
    "BackendLink",
    "BackendUnavailableError",
    "Backoff",
    "DrainReport",
    "GatewayService",
    "LoopSchedule",
    "LoopScheduler",
    "NodeState",
    "ServiceConfig",
    "Spool",
    "SpoolCorruptError",
    "SpoolItem",
    "Uploader",
    "check_registry",
    "registry_result",
    "retry_after",
    "strict_json",
]
