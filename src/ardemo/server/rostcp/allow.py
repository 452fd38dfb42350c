"""Which peers may connect to the ROS-TCP endpoint (the protocol has no authentication)."""

from __future__ import annotations

import ipaddress
from collections.abc import Sequence

from ...errors import ArdemoError

_LOOPBACK = ("127.0.0.0/8", "::1/128")

Network = ipaddress.IPv4Network | ipaddress.IPv6Network


def parse_allow(allow: Sequence[str] | None) -> list[Network]:
    """Allow-list entries -> networks. Entries: an address (``192.168.1.20``), a network
    (``192.168.1.0/24``), ``localhost`` (loopback), or ``*`` (any address). None = loopback only."""
    if allow is None:
        allow = ["localhost"]
    nets: list[Network] = []
    for entry in allow:
        e = str(entry).strip()
        if e in ("localhost", "loopback"):
            nets.extend(ipaddress.ip_network(n) for n in _LOOPBACK)
        elif e in ("*", "any", "all"):
            nets.extend([ipaddress.ip_network("0.0.0.0/0"), ipaddress.ip_network("::/0")])
        else:
            try:
                nets.append(ipaddress.ip_network(e.split("%")[0], strict=False))
            except ValueError:
                raise ArdemoError(f"'{e}' in the ROS-TCP allow-list is not an IP address or network.") from None
    return nets


def _peer_address(host: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        a = ipaddress.ip_address(host.split("%")[0])
    except ValueError:
        return None
    if isinstance(a, ipaddress.IPv6Address) and a.ipv4_mapped is not None:
        return a.ipv4_mapped  # a dual-stack socket reports IPv4 peers as ::ffff:a.b.c.d
    return a


def is_allowed(host: str, networks: Sequence[Network]) -> bool:
    """Whether a peer address falls in one of the allowed networks."""
    a = _peer_address(host)
    return a is not None and any(a.version == n.version and a in n for n in networks)


def _is_loopback_host(host: str) -> bool:
    if host in ("localhost",):
        return True
    a = _peer_address(host)
    return a is not None and a.is_loopback


def exposure_warning(host: str, port: int | None = None, allow: Sequence[str] | None = None) -> str | None:
    """The warning to print when the endpoint is reachable beyond this machine, else None.

    ROS-TCP has no authentication or encryption: anyone whose address is allowed can drive the IK,
    start and stop takes and read the joint stream.
    """
    nets = parse_allow(allow)
    if _is_loopback_host(host):
        return None
    loop_only = all(n.is_loopback for n in nets)
    where = f"{host}:{port}" if port is not None else host
    if loop_only:
        return (
            f"ROS-TCP endpoint listening on {where}, but its allow-list admits loopback only: a headset "
            f"on the network will be refused until you allow its address."
        )
    return (
        f"ROS-TCP endpoint listening on {where} beyond loopback, allowing {', '.join(str(n) for n in nets)}. "
        f"The ROS-TCP protocol has no authentication or encryption: any program at an allowed address "
        f"can send goals, start and stop recordings and read the joint stream. Use it only on a trusted lab network."
    )
