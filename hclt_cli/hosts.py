"""Which hosts are this machine only: a server hclt starts (the live view, a local Ray
instance) stays on loopback unless the user names another interface, and says so when
it does not."""

from __future__ import annotations

import ipaddress

LOOPBACK = "127.0.0.1"


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) reaches this machine only; a host
    name other than ``localhost`` may resolve to any interface, so it is not."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False
