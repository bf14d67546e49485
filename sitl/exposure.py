"""Who can reach the vehicle: the refusal to open its command ports (MAVLink sockets, the Zenoh
listen endpoints) beyond this machine while anyone who can send a datagram could fly it, that
is, unless MAVLink signing is required (a key, and ``MAV_SIGN_CFG`` >= 1) or ``--insecure``
says that this is wanted (in a container, say, whose published ports decide)."""

from __future__ import annotations

import ipaddress
import socket


def is_loopback_host(host: str) -> bool:
    """Whether ``host`` (a name or an address) is this machine's loopback only."""
    host = host.strip().strip("[]")
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0].split("%")[0]).is_loopback
                               for i in infos)


def endpoint_host(endpoint: str) -> str:
    """The host of a Zenoh endpoint ``proto/HOST:PORT[#options]``."""
    address = endpoint.split("#", 1)[0].split("/", 1)[-1]
    return address.rpartition(":")[0] or address


def exposure_refusal(bind: str, zenoh_listen: tuple[str, ...], signing_required: bool,
                     insecure: bool) -> str | None:
    """The one-line reason not to start, or None."""
    if signing_required or insecure:
        return None
    wide = [f"--bind {bind}"] if not is_loopback_host(bind) else []
    wide += [f"--zenoh-listen {e}" for e in zenoh_listen if not is_loopback_host(endpoint_host(e))]
    if not wide:
        return None
    return (f"{' and '.join(wide)} would let other machines fly the vehicle without MAVLink "
            "signing; give --signing-key FILE (signing is then required) or --insecure")
