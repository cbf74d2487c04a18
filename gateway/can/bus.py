"""The bus factory: a python-can ``Bus(interface=..., channel=..., bitrate=...)`` from settings.

``virtual`` (the default) is an in-process bus: every bus opened on the same channel name in this
process sees the others' frames, which is how the simulated nodes and the gateway meet in tests
and in ``ema gateway --simulate``. Real hardware is ``socketcan`` on ``can0`` (see docs/gateway.md).
``udp_multicast`` is refused: it sends the frames off this host.
"""

from __future__ import annotations

from typing import Any

import can

from gateway.settings import GatewaySettings

__all__ = ["BusOpenError", "open_bus"]


class BusOpenError(RuntimeError):
    """The CAN interface could not be opened; the message says which and why, in one line."""


def open_bus(
    settings: GatewaySettings | None = None,
    *,
    interface: str | None = None,
    channel: str | None = None,
    bitrate: int | None = None,
    preserve_timestamps: bool = False,
) -> can.BusABC:
    """Open the bus the settings (or the overrides) name.

    Parameters
    ----------
    settings : GatewaySettings, optional
        Interface, channel and bitrate (default: from the environment).
    interface, channel, bitrate : optional
        Override the settings.
    preserve_timestamps : bool
        ``virtual`` only: keep the timestamps the sender put on its frames (simulated time)
        instead of stamping the wall-clock time of sending.

    Raises
    ------
    BusOpenError
        The interface is unknown, missing, or refuses to open.
    """
    s = settings or GatewaySettings()
    iface = interface or s.can_interface
    chan = channel or s.can_channel
    rate = bitrate or s.can_bitrate
    if iface == "udp_multicast":
        raise BusOpenError(
            "udp_multicast sends the frames off this host: use virtual (in-process) or socketcan"
        )
    kwargs: dict[str, Any] = {"interface": iface, "channel": chan}
    if iface == "virtual":
        kwargs["preserve_timestamps"] = preserve_timestamps
    elif rate:
        kwargs["bitrate"] = rate
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BusOpenError(f"cannot open CAN interface {iface!r} channel {chan!r}: {text}") from None
