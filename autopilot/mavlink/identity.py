"""Who the vehicle is on the wire: HEARTBEAT, AUTOPILOT_VERSION and PROTOCOL_VERSION.

The vehicle identifies as a PX4 autopilot (``MAV_AUTOPILOT_PX4``) with PX4's custom-mode
encoding, for compatibility: it is the only identity on which QGroundControl's Fly view, MAVSDK
and MAVProxy/pymavlink read the same bytes the same way (reference mavlink-interop.md §2). It
does not run PX4; ``flight_sw_version`` claims PX4 1.15.0 of type DEV so that QGC neither warns
about an old firmware nor looks for a newer stable release.
"""

from __future__ import annotations

import zlib

from autopilot.mavlink.dialect import PROTOCOL_VERSION, mavlink
from autopilot.wire import (
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
)

MAV_TYPE = mavlink.MAV_TYPE_QUADROTOR
MAV_AUTOPILOT = mavlink.MAV_AUTOPILOT_PX4

#: What the vehicle implements (no FTP, no attitude setpoints, no terrain).
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
)
#: PX4 1.15.0, FIRMWARE_VERSION_TYPE_DEV (bytes major.minor.patch.type).
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV
MAVLINK_VERSION = 3


def base_mode(main: int, armed: bool) -> int:
    """HEARTBEAT.base_mode as PX4 sets it: custom mode enabled, the flags of the mode family,
    and the armed bit."""
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if main == PX4_MAIN_AUTO or main == PX4_MAIN_OFFBOARD:
        flags |= (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                  | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
    elif main == PX4_MAIN_POSCTL:
        flags |= (mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                  | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                  | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def system_status(armed: bool, failsafe: bool, crashed: bool) -> int:
    if crashed:
        return mavlink.MAV_STATE_EMERGENCY
    if failsafe:
        return mavlink.MAV_STATE_CRITICAL
    return mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY


def heartbeat(custom_mode: int, main: int, armed: bool, failsafe: bool = False,
              crashed: bool = False) -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(
        MAV_TYPE, MAV_AUTOPILOT, base_mode(main, armed), custom_mode,
        system_status(armed, failsafe, crashed), MAVLINK_VERSION,
    )


def autopilot_version(sysid: int, version: str = "0.1.0") -> mavlink.MAVLink_message:
    # flight_custom_version carries a hash of our own version string (PX4 puts its git hash)
    h = zlib.crc32(f"morphquad {version}".encode()).to_bytes(4, "little") * 2
    return mavlink.MAVLink_autopilot_version_message(
        capabilities=CAPABILITIES, flight_sw_version=FLIGHT_SW_VERSION,
        middleware_sw_version=0, os_sw_version=0, board_version=0,
        flight_custom_version=list(h), middleware_custom_version=[0] * 8,
        os_custom_version=[0] * 8, vendor_id=0, product_id=0, uid=sysid,
    )


def protocol_version() -> mavlink.MAVLink_message:
    return PROTOCOL_VERSION.encode(version=200, min_version=100, max_version=200,
                                   spec_version_hash=[0] * 8, library_version_hash=[0] * 8)
