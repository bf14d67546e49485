"""Free ports on loopback, for the vehicles and tools a script starts.

A port is free if it can be bound right now. Ports handed out once are not handed out again by
this process, so that two vehicles started one after the other (before either has bound its
ports) do not get the same one.
"""

from __future__ import annotations

import socket
import threading

_LOCK = threading.Lock()
_HANDED_OUT: set[int] = set()


def _kind(tcp: bool) -> int:
    return socket.SOCK_STREAM if tcp else socket.SOCK_DGRAM


def port_is_free(port: int, tcp: bool = False) -> bool:
    """Whether UDP (or TCP) ``port`` on 127.0.0.1 can be bound right now."""
    with socket.socket(socket.AF_INET, _kind(tcp)) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port(tcp: bool = False, count: int = 1) -> int:
    """The first of ``count`` consecutive UDP (or TCP) ports on 127.0.0.1 that are free now
    and not handed out before by this process."""
    with _LOCK:
        for _ in range(200):
            with socket.socket(socket.AF_INET, _kind(tcp)) as probe:
                probe.bind(("127.0.0.1", 0))
                base = probe.getsockname()[1]
            ports = range(base, base + count)
            if (base + count <= 65536 and not _HANDED_OUT.intersection(ports)
                    and all(port_is_free(p, tcp) for p in ports)):
                _HANDED_OUT.update(ports)
                return base
    raise RuntimeError(f"no run of {count} free {'TCP' if tcp else 'UDP'} ports on 127.0.0.1")
