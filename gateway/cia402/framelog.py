"""Raw CAN frames of each CiA 402 test (``ema gateway --profile cia402 --save-can DIR``).

A `RecordingNetwork` is a ``canopen.Network`` that also shows the frames the gateway sends
(SYNC, RPDOs, SDO requests, NMT) to its recorders; a `FrameRecorder` keeps, from the start of a
test to its end, every frame of one drive (its COB-IDs: 0x080 + id EMCY, 0x180-0x580 + id PDOs
and SDO, 0x600 + id SDO, 0x700 + id heartbeat), the SYNC and the NMT commands, in time order.
Written as ``.blf`` or ``.asc`` by python-can, readable by any CANopen tool.
"""

from __future__ import annotations

import logging
import threading
import time
from datetime import datetime
from pathlib import Path

import can
import canopen

from gateway.can.canlog import write_can_log

__all__ = ["FrameRecorder", "RecordingNetwork", "save_test_log"]

log = logging.getLogger("gateway")


class FrameRecorder(can.Listener):
    """The frames of one drive's test."""

    def __init__(self, node_id: int) -> None:
        self.ids = {0x000, 0x080} | {base + node_id for base in (0x080, 0x180, 0x200, 0x280, 0x300, 0x380)}
        self.ids |= {base + node_id for base in (0x400, 0x480, 0x500, 0x580, 0x600, 0x700)}
        self.frames: list[can.Message] = []
        self._lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        """A frame heard on the bus, or sent by the gateway."""
        if msg.arbitration_id in self.ids and not msg.is_error_frame:
            with self._lock:
                self.frames.append(msg)

    def sorted_frames(self) -> list[can.Message]:
        """The frames in time order."""
        with self._lock:
            return sorted(self.frames, key=lambda m: m.timestamp)


class RecordingNetwork(canopen.Network):
    """A ``canopen.Network`` whose sent frames its recorders see too (a bus does not echo them)."""

    def __init__(self, bus: can.BusABC | None = None) -> None:
        super().__init__(bus)
        self.recorders: list[FrameRecorder] = []

    def start(self, recorder: FrameRecorder) -> None:
        """Record from now on (received frames through the notifier, sent ones here)."""
        self.recorders.append(recorder)
        if self.notifier is not None:
            self.notifier.add_listener(recorder)

    def stop(self, recorder: FrameRecorder) -> None:
        """Stop recording."""
        if recorder in self.recorders:
            self.recorders.remove(recorder)
        if self.notifier is not None and recorder in self.notifier.listeners:
            self.notifier.remove_listener(recorder)

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        """Send, and show the frame to the recorders with the time it was sent."""
        stamp = time.time()
        super().send_message(can_id, data, remote)
        if self.recorders:
            msg = can.Message(
                timestamp=stamp, arbitration_id=can_id, data=bytes(data), is_extended_id=can_id > 0x7FF
            )
            for r in list(self.recorders):
                r.on_message_received(msg)


def save_test_log(
    directory: Path, fmt: str, actuator_id: str, started_at: datetime, recorder: FrameRecorder, ok: bool
) -> str | None:
    """Write a test's frames as ``DIR/<actuator>-<start>-ok|failed.<fmt>``; its name, or None (said)."""
    stamp = started_at.strftime("%Y%m%dT%H%M%S%fZ")
    path = directory / f"{actuator_id}-{stamp}-{'ok' if ok else 'failed'}.{fmt}"
    try:
        directory.mkdir(parents=True, exist_ok=True)
        write_can_log(path, recorder.sorted_frames())
    except (OSError, ValueError) as exc:
        log.warning("cannot save the CAN log %s: %s", path, exc)
        return None
    log.info("saved the raw CAN frames of the test in %s", path)
    return path.name
