"""Where hclt's own servers listen (``--live``, ``--select``): ``[HOST:]PORT``, loopback
unless the user names another host, since what they serve — the camera's images — is
not for the whole network (:func:`hclt_cli.hosts.is_loopback` tells which hosts are)."""

from __future__ import annotations

import socket

from hclt_cli.errors import InputError
from hclt_cli.hosts import LOOPBACK


def parse_address(text: str, option: str = "--live") -> tuple[str, int]:
    """``PORT``, ``HOST:PORT`` or ``[IPv6]:PORT`` → (host, port), the host
    :data:`~hclt_cli.hosts.LOOPBACK` when none is given; port 0 takes a free one.
    ``option`` names the option in the error message."""
    host, sep, port_text = text.strip().rpartition(":")
    host = host.strip("[]") if sep else LOOPBACK
    try:
        port = int(port_text)
    except ValueError:
        raise InputError(f"{option} expects [HOST:]PORT, got {text!r}") from None
    if not 0 <= port <= 65535 or not host:
        raise InputError(f"{option} expects [HOST:]PORT with a port in 0..65535, got {text!r}")
    return host, port


def shown_host(host: str) -> str:
    """``host`` as it goes before ``:PORT`` in a URL or a message: an IPv6 address in
    brackets (``[::1]``), so that its colons are not read as the port's."""
    return f"[{host}]" if ":" in host else host


def address_family(host: str) -> socket.AddressFamily:
    """The socket family that serves ``host``: IPv6 for an IPv6 address, else IPv4 (the
    standard library's servers open IPv4 sockets whatever the address)."""
    return socket.AF_INET6 if ":" in host else socket.AF_INET
