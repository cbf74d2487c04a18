"""Webhook URLs: http(s) only, and no loopback, link-local or private address (SSRF).

The host is resolved and every address it resolves to is checked, when a webhook is created or
changed and again before each delivery (a name may be re-pointed later). ``EMA_WEBHOOK_ALLOW_PRIVATE=1``
lifts the address rule, for receivers on the same host or network.
"""

from __future__ import annotations

import ipaddress
import socket
from urllib.parse import urlsplit

__all__ = ["UrlRefused", "check_address", "check_syntax"]


class UrlRefused(ValueError):  # noqa: N818 - it reads as what happened
    """A webhook URL that is not allowed; the message names the rule."""


def check_syntax(url: str) -> str:
    """The URL if it is an absolute http(s) URL with a host; raises `UrlRefused` otherwise."""
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https"):
        raise UrlRefused(f"must be an http or https URL, not {parts.scheme or 'one without a scheme'!r}")
    if not parts.hostname:
        raise UrlRefused("has no host")
    if parts.username or parts.password:
        raise UrlRefused("may not carry credentials (user:password@); the signature authenticates")
    try:
        _ = parts.port
    except ValueError:
        raise UrlRefused("has an invalid port") from None
    return url


def _kind(ip: ipaddress.IPv4Address | ipaddress.IPv6Address) -> str | None:
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        return _kind(ip.ipv4_mapped)
    if ip.is_loopback:
        return "loopback"
    if ip.is_link_local:
        return "link-local"
    if ip.is_unspecified or ip.is_multicast or ip.is_reserved:
        return "reserved"
    if ip.is_private or not ip.is_global:
        return "private"
    return None


def check_address(url: str, allow_private: bool) -> None:
    """Refuse a URL whose host resolves to a loopback, link-local or private address.

    Raises
    ------
    UrlRefused
        The message names the address and the rule, or says that the host does not resolve.
    """
    parts = urlsplit(check_syntax(url))
    host = parts.hostname or ""
    port = parts.port or (443 if parts.scheme == "https" else 80)
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise UrlRefused(f"host {host!r} does not resolve ({exc})") from None
    if allow_private:
        return
    for info in infos:
        ip = ipaddress.ip_address(info[4][0])
        kind = _kind(ip)
        if kind is not None:
            raise UrlRefused(
                f"host {host!r} resolves to {ip}, a {kind} address: webhooks may not target loopback, "
                "link-local or private addresses (set EMA_WEBHOOK_ALLOW_PRIVATE=1 to allow them)"
            )
