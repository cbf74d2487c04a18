"""The backend's test requests for the cia402 profile: polled, claimed, answered after the upload.

As on the DBC profile (docs/gateway.md, "Registry and test requests"): every ``poll_s`` the
gateway lists ``GET /test-requests?state=pending``, claims those for drives on its bus
(``POST .../claim``: one gateway gets each), runs the test at once, and answers with
``{"ok": true, "test_uid": ...}`` behind the test's record in the spool, or ``{"ok": false,
"detail": <reason>}`` when the test failed or the drive is not tested. A closed-loop request
(``kind`` ``loop``) for one of its drives is claimed and answered failed with the reason
(`LOOP_REFUSAL`): no other gateway reaches the drive, so left pending it would wait for ever.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import Future
from functools import partial
from typing import Any

from gateway.jobs import Jobs
from gateway.service.spool import Spool
from gateway.service.uploader import Backend, BackendUnavailableError, problem_detail

__all__ = ["LOOP_REFUSAL", "TestRequests"]

LOOP_REFUSAL = (
    "the cia402 profile runs no closed-loop test: the live loop that carries it is the DBC "
    "profile's (ema gateway --closed-loop); request a perturbation test (kind test) for this "
    "drive, or identify its own position loop from a record with ema identify-loop"
)
"""The answer to a closed-loop test request for a drive on a cia402 gateway's bus."""

log = logging.getLogger("gateway")


class TestRequests:
    """Polls and claims test requests; the service asks which are claimed for a drive.

    Parameters
    ----------
    backend : Backend
        The backend.
    jobs : Jobs
        Executor for the calls.
    spool : Spool
        Where the answers go (behind the test's record).
    poll_s : float
        Period of the polls [s].
    """

    __test__ = False

    def __init__(self, backend: Backend, jobs: Jobs, spool: Spool, poll_s: float = 5.0) -> None:
        self.backend = backend
        self.jobs = jobs
        self.spool = spool
        self.poll_s = poll_s
        self.claimed: dict[str, list[int]] = {}  # actuator id -> claimed request ids, not yet run
        self._seen: set[int] = set()
        self.refused: list[int] = []  # closed-loop requests answered failed (LOOP_REFUSAL)
        self._poll: Future[list[dict[str, Any]]] | None = None
        self._claims: dict[int, tuple[Future[Any], str, str]] = {}  # id -> claim, actuator, kind
        self._next_poll = 0.0

    def tick(self, now: float, ours: Callable[[str], bool]) -> None:
        """Poll when due; claim the pending requests for ``ours(actuator_id)``; collect results."""
        if self._poll is None and now >= self._next_poll:
            self._next_poll = now + self.poll_s
            self._poll = self.jobs.submit(self.backend.pending_requests)
        if self._poll is not None and self._poll.done():
            fut, self._poll = self._poll, None
            try:
                pending = fut.result()
            except BackendUnavailableError as exc:
                log.debug("cannot poll test requests: %s", exc)
                pending = []
            for req in pending:
                rid, aid = req.get("request_id"), req.get("actuator_id")
                kind = req.get("kind", "test")
                if kind not in ("test", "loop"):
                    continue
                if isinstance(rid, int) and isinstance(aid, str) and ours(aid) and rid not in self._seen:
                    self._seen.add(rid)
                    claim = partial(self.backend.claim, rid, (kind,))
                    self._claims[rid] = (self.jobs.submit(claim), aid, kind)
        for rid, (fut_c, aid, kind) in list(self._claims.items()):
            if not fut_c.done():
                continue
            del self._claims[rid]
            try:
                r = fut_c.result()
            except BackendUnavailableError:
                self._seen.discard(rid)  # try again at the next poll
                continue
            if r.status_code != 200:
                log.info("test request %d for %s went to another gateway: %s", rid, aid, problem_detail(r))
                continue
            who = r.json().get("requested_by", "someone")
            if kind == "loop":
                # the drive is on this bus, so no other gateway can run it: say why at once rather
                # than leave the request pending for ever
                log.info("closed-loop test of %s requested by %s (request %d): refused", aid, who, rid)
                if self.answer([rid], None, LOOP_REFUSAL):
                    self.refused.append(rid)
                continue
            log.info("test of %s requested by %s (request %d): claimed", aid, who, rid)
            self.claimed.setdefault(aid, []).append(rid)

    @property
    def busy(self) -> bool:
        """A poll or a claim is in flight."""
        return self._poll is not None or bool(self._claims)

    def take(self, actuator_id: str) -> list[int]:
        """The requests a test of this actuator now answers (they are then the test's)."""
        return self.claimed.pop(actuator_id, [])

    def answer(self, request_ids: list[int], test_uid: str | None, detail: str) -> int:
        """Spool the answers of the requests a test answered; returns how many were spooled.

        One the spool cannot take (a full disk) is logged: its claim lapses at the backend, which
        offers it again, and it is claimed anew then."""
        done = 0
        for rid in request_ids:
            try:
                self.spool.put_completion(rid, test_uid is not None, test_uid, detail)
            except OSError as exc:
                log.error(
                    "cannot write to the spool %s: %s; request %d is asked again later",
                    self.spool.dir,
                    exc,
                    rid,
                )
                self._seen.discard(rid)
                continue
            done += 1
        return done
