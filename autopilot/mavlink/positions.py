"""The one decoder of MAVLink positions: a coordinate frame and the numbers a message carries
in it, to the project's ``frames.Position`` (local ENU, NaN where not given, the height's
datum). Commands, offboard setpoints and mission items all decode through here; each says
which frames it accepts.

Global frames: latitude/longitude in degrees (both NaN: not given), altitude AMSL (GLOBAL),
above home (GLOBAL_RELATIVE_ALT) or above the ground (GLOBAL_TERRAIN_ALT). Local frames:
LOCAL_NED and LOCAL_ENU, metres from the origin.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.frames import Datum, Position, TangentPlane, ned_to_enu_given
from autopilot.mavlink.dialect import mavlink as M
from autopilot.wire import MAX_DISTANCE_M

GLOBAL_AMSL = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
GLOBAL_RELATIVE = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
GLOBAL_TERRAIN = frozenset({M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
GLOBAL_FRAMES = GLOBAL_AMSL | GLOBAL_RELATIVE | GLOBAL_TERRAIN
LOCAL_FRAMES = frozenset({M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_ENU})


def global_position(frame: int, lat: float, lon: float, alt: float, origin: TangentPlane,
                    max_distance: float | None = MAX_DISTANCE_M
                    ) -> tuple[Position | None, str | None]:
    """The position of a global frame, or None and why it is refused (beyond
    ``max_distance`` from the origin, None: no limit)."""
    if frame in GLOBAL_AMSL:
        datum = Datum.ORIGIN
    elif frame in GLOBAL_RELATIVE:
        datum = Datum.HOME
    elif frame in GLOBAL_TERRAIN:
        datum = Datum.GROUND
    else:
        return None, f"frame {frame} not supported"
    enu = np.full(3, np.nan)
    if not (math.isnan(lat) and math.isnan(lon)):
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return None, f"latitude/longitude {lat:g}, {lon:g} out of range"
        e, n, _ = origin.to_local(lat, lon, origin.alt0)
        if max_distance is not None and math.hypot(e, n) > max_distance:
            return None, f"position more than {max_distance / 1000:g} km from the origin"
        enu[0], enu[1] = e, n
    if math.isinf(alt):
        return None, "altitude is infinite"
    if not math.isnan(alt):
        enu[2] = alt - origin.alt0 if datum is Datum.ORIGIN else alt
    return Position(enu, datum), None


def local_position(frame: int, x: float, y: float, z: float) -> Position | None:
    """The position of a local frame (NaN components: not given); None if not one."""
    if frame == M.MAV_FRAME_LOCAL_NED:
        return Position(ned_to_enu_given(np.array([x, y, z], dtype=float)))
    if frame == M.MAV_FRAME_LOCAL_ENU:
        return Position(np.array([x, y, z], dtype=float))
    return None


def within_range(enu: np.ndarray) -> bool:
    """Whether a local position is within MAX_DISTANCE_M of the origin horizontally."""
    return bool(np.all(np.abs(np.nan_to_num(enu[0:2])) <= MAX_DISTANCE_M))
