"""Opening a pymavlink connection from an address a user typed, with one clear error.

pymavlink raises whatever its transport raises (a ValueError for a port that is not a number,
an OSError for a port another program holds, ...); ``open_mavlink`` turns each into a
``MavlinkOpenError`` whose message names the address and what to change.
"""

from __future__ import annotations

import errno
from typing import Any

from pymavlink import mavutil

EXAMPLE = "udpin:127.0.0.1:14550"


class MavlinkOpenError(OSError):
    """A MAVLink connection that cannot be opened; the message says why."""


def open_mavlink(address: str, **kwargs: Any) -> Any:
    """``mavutil.mavlink_connection(address, **kwargs)``, or ``MavlinkOpenError``."""
    try:
        return mavutil.mavlink_connection(address, **kwargs)
    except OSError as exc:
        why = exc.strerror or str(exc)
        if exc.errno == errno.EADDRINUSE:
            why += " (another program, e.g. QGroundControl or MAVProxy, holds that port; " \
                   "close it or choose another address)"
        raise MavlinkOpenError(f"cannot open MAVLink connection {address!r}: {why}") from None
    except Exception as exc:  # noqa: BLE001 - pymavlink raises ValueError, IndexError, ...
        raise MavlinkOpenError(
            f"cannot open MAVLink connection {address!r}: not a valid address ({exc}); "
            f"expected e.g. {EXAMPLE}") from None
