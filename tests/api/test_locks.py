"""The per-actuator upload locks live only while in use (no growth with every new id)."""

from __future__ import annotations

import asyncio

from backend.locks import KeyedLocks
from tests.api.conftest import Api, make_record


def test_a_key_lock_is_exclusive_and_dropped_after_its_last_user() -> None:
    locks = KeyedLocks()
    order: list[str] = []

    async def user(key: str, name: str, gate: asyncio.Event | None) -> None:
        async with locks.hold(key):
            order.append(f"{name}+")
            if gate is not None:
                await gate.wait()
            order.append(f"{name}-")

    async def main() -> None:
        gate = asyncio.Event()
        first = asyncio.create_task(user("A", "a1", gate))
        await asyncio.sleep(0)
        second = asyncio.create_task(user("A", "a2", None))
        other = asyncio.create_task(user("B", "b", None))
        await asyncio.sleep(0)
        await asyncio.sleep(0)
        assert len(locks) == 1, "B came and went; A is held and waited for"
        assert order == ["a1+", "b+", "b-"]
        gate.set()
        await asyncio.gather(first, second, other)

    asyncio.run(main())
    assert order == ["a1+", "b+", "b-", "a1-", "a2+", "a2-"]
    assert len(locks) == 0


def test_uploads_with_new_ids_leave_no_lock_behind(api: Api) -> None:
    locks = api.client.app.state.locks  # type: ignore[attr-defined]
    for n in range(6):
        assert api.upload(make_record(n, actuator_id=f"EMA-NEW-{n}")).status_code == 201
    assert len(locks) == 0
