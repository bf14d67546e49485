"""The wire contract, written once: every side (autopilot, SITL, ground scripts) imports it.

- the arm configurations, the fold command (MAV_CMD_USER_1) and the mission item commands;
- PX4's custom-mode numbers (the vehicle identifies as a PX4 autopilot for compatibility);
- the Zenoh key space and the binary record of each topic, versioned, with the schema the
  SITL publishes so that a tool knowing only Zenoh can decode every sample.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

# --- arm configurations (paper Table 1) -------------------------------------------------------

_Q, _H = 0.25 * math.pi, 0.5 * math.pi


@dataclass(frozen=True)
class Configuration:
    id: int  #: the fold command's param1
    name: str
    sigma: tuple[float, float, float, float]  #: arm angles of servos 1..4 [rad]


CONFIGURATIONS: tuple[Configuration, ...] = (
    Configuration(1, "X", (_Q, _Q, _Q, _Q)),
    Configuration(2, "Y", (_Q, _Q, _H, 0.0)),
    Configuration(3, "YI", (_H, 0.0, _Q, _Q)),
    Configuration(4, "H", (_H, 0.0, _H, 0.0)),
    Configuration(5, "T", (0.0, _H, _H, 0.0)),
    Configuration(6, "O", (math.pi, math.pi, math.pi, math.pi)),
)
CONFIG_BY_ID = {c.id: c for c in CONFIGURATIONS}
CONFIG_BY_NAME = {c.name: c for c in CONFIGURATIONS}
#: Reported while the arms are between configurations or set one by one.
CONFIG_NONE = 0

#: The fold command: COMMAND_LONG/COMMAND_INT and mission item; param1 = configuration id,
#: param2 = transition time in seconds (0 or NaN: the MORPH_TIME parameter).
MAV_CMD_FOLD = 31010  # MAV_CMD_USER_1


class MissionCommand(IntEnum):
    """The mission item commands the vehicle executes, as the modes know them. The values are
    MAVLink's MAV_CMD numbers: they cross the wire as MISSION_ITEM_INT.command."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TURNS = 18
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_DELAY = 93
    CONDITION_DELAY = 112
    DO_JUMP = 177
    DO_CHANGE_SPEED = 178
    DO_SET_ACTUATOR = 187
    FOLD = MAV_CMD_FOLD


#: NAMED_VALUE_FLOAT name carrying the current configuration id (0 while moving).
FOLD_STATUS_NAME = "FOLD_CFG"

SIGMA_MIN, SIGMA_MAX = 0.0, math.pi  #: servo travel [rad]


def arm_angle(actuator_value: float) -> float:
    """Arm angle [rad] of a MAV_CMD_DO_SET_ACTUATOR value in [-1, 1] (the servo's travel)."""
    return SIGMA_MIN + (actuator_value + 1.0) * 0.5 * (SIGMA_MAX - SIGMA_MIN)


# --- PX4 custom modes (main mode in bits 16-23, sub mode in bits 24-31) ------------------------

PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION = 1, 2, 3, 4
PX4_AUTO_RTL, PX4_AUTO_LAND = 5, 6
PX4_POSCTL_ORBIT = 1  # sub mode of POSCTL: MAV_CMD_DO_ORBIT flies it


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 main/sub mode."""
    return (main << 16) | (sub << 24)


def px4_mode_parts(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


# --- addresses (as PX4 SITL, so that every ground tool's default finds the vehicle) ----------

GCS_REMOTE_PORT = 14550  #: telemetry goes here (QGroundControl, MAVProxy listen on it)
API_REMOTE_BASE = 14540  #: + instance: the API profile (MAVSDK, MAVROS, scripts)
GCS_LOCAL_BASE, API_LOCAL_BASE = 18570, 14580  #: + instance: the vehicle's own UDP ports
ZENOH_PORT_BASE = 7447  #: + instance: the vehicle's Zenoh session listens on tcp/127.0.0.1:port
#: Default home (PX4 SITL's): origin of the local tangent plane, degrees and m AMSL.
DEFAULT_HOME = (47.397742, 8.545594, 488.0)
#: Farthest a target (waypoint, setpoint, home) may be from the origin of the local frame [m]
#: (the tangent plane is a map of the vehicle's neighbourhood).
MAX_DISTANCE_M = 50_000.0


#: Highest vehicle instance: its system id N + 1 must stay a valid MAVLink one (1..254).
MAX_INSTANCE = 253


def sysid_of_instance(instance: int) -> int:
    """Vehicle instance N has MAVLink system id N + 1 (0 is not a valid system id)."""
    return instance + 1


def instance_of_sysid(sysid: int) -> int:
    return sysid - 1


# --- Zenoh key space and records -------------------------------------------------------------

KEY_PREFIX = "morphquad"
TOPICS = ("state", "reference", "control", "estimate", "ekf", "timing", "event")
SCHEMA_TOPIC = "schema"
RECORD_VERSION = 1


def zenoh_key(sysid: int, topic: str) -> str:
    """Key expression of a topic of vehicle ``sysid``: morphquad/<sysid>/<topic>."""
    return f"{KEY_PREFIX}/{sysid}/{topic}"


#: The per-topic sequence number is a uint32: it counts modulo this.
SEQ_MODULUS = 1 << 32


def _record(*fields: tuple) -> np.dtype:
    return np.dtype([("t_us", "<u8"), ("seq", "<u4"), *fields])


#: One little-endian, packed record per sample. Every record starts with the simulation time
#: in microseconds and a per-topic sequence number (gaps reveal lost samples).
RECORDS: dict[str, np.dtype] = {
    "state": _record(
        ("pos", "<f8", 3),  # CoG position, world ENU [m]
        ("vel", "<f8", 3),  # CoG velocity, world ENU [m/s]
        ("euler", "<f8", 3),  # roll, pitch, yaw, ZYX, paper frames [rad]
        ("rates", "<f8", 3),  # body rates p, q, r, body FLU [rad/s]
        ("sigma", "<f8", 4),  # arm angles [rad]
        ("omega", "<f8", 4),  # rotor speeds [rad/s]
    ),
    "reference": _record(
        ("pos", "<f8", 3),  # desired position [m]
        ("vel", "<f8", 3),  # desired velocity [m/s]
        ("acc", "<f8", 3),  # desired acceleration [m/s^2]
        ("yaw", "<f8"),  # desired yaw [rad]
        ("yaw_rate", "<f8"),  # desired yaw rate [rad/s]
        ("sigma", "<f8", 4),  # arm angle set points fed to the servo PIDs [rad]
        ("config", "u1"),  # target configuration id (0: none / arms set one by one)
        ("mode", "u1"),  # PX4 main mode
        ("sub_mode", "u1"),  # PX4 sub mode
    ),
    "control": _record(
        ("u", "<f8", 4),  # U1 thrust [N], U2..U4 torques [N m], as demanded
        ("ux", "<f8"),  # horizontal virtual controls of eq. (60)
        ("uy", "<f8"),
        ("att_d", "<f8", 3),  # desired roll, pitch (command-filtered), yaw [rad]
        ("omega_cmd", "<f8", 4),  # rotor speed commands after allocation [rad/s]
        ("servo_v", "<f8", 4),  # servo drive voltages [V]
        ("saturation", "u1"),  # allocation saturation flags
    ),
    "estimate": _record(
        ("correction", "<f8", 6),  # robust correction term v2 per channel x,y,z,phi,theta,psi
        ("integral", "<f8", 6),  # super-twisting integral state; dob's disturbance estimate
                                 # (m/s^2, rad/s^2); 0 for controllers with neither
    ),
    "ekf": _record(  # the on-board EKF's estimate, published only when the autopilot flies on it
        ("pos", "<f8", 3),  # CoG position, world ENU [m]
        ("vel", "<f8", 3),  # CoG velocity, world ENU [m/s]
        ("euler", "<f8", 3),  # roll, pitch, yaw, ZYX, paper frames [rad]
        ("gyro_bias", "<f8", 3),  # body FLU [rad/s]
        ("accel_bias", "<f8", 3),  # body FLU [m/s^2]
        ("var", "<f8", 15),  # covariance diagonal: position, velocity, attitude error, gyro
                             # bias, accelerometer bias (3 each; m^2, (m/s)^2, rad^2, ...)
    ),
    "timing": _record(
        ("lag_us", "<i8"),  # wall clock minus simulation clock, paced runs [us]
        ("overruns", "<u4"),  # ticks the pacer gave up on, cumulative
        ("step_us", "<f4"),  # wall time of the last tick's work [us]
        ("speed", "<f4"),  # requested speed factor (0: as fast as possible)
        ("mav_over_budget", "<u4"),  # MAVLink frames dropped by the flood budgets, cumulative
    ),
    "event": _record(
        ("kind", "<u2"),  # EVENT_* below
        ("value", "<f8"),  # kind-specific number (mode, configuration id, ...)
        ("text", "S64"),  # human-readable, ASCII, NUL-padded
    ),
}

EVENT_MODE, EVENT_ARMING, EVENT_FOLD_START, EVENT_FOLD_DONE, EVENT_FOLD_FAILED = 1, 2, 3, 4, 5
EVENT_FAILSAFE, EVENT_CRASH, EVENT_MISSION_ITEM, EVENT_LANDED = 6, 7, 8, 9
EVENT_TEXT = 10  # a message for the operator (refusals, warnings), value = MAV_SEVERITY
#: A non-finite or diverging number: the text names the quantity, its value and the time;
#: value = NUMERICAL_PLANT (the simulated state) or NUMERICAL_CONTROLLER (its output).
EVENT_NUMERICAL = 11
NUMERICAL_PLANT, NUMERICAL_CONTROLLER = 1.0, 2.0


def schema() -> dict:
    """The record layouts as plain JSON-able data: per topic, its key suffix, record size and
    every field's offset, numpy type string and element count."""
    topics = {}
    for topic, dt in RECORDS.items():
        fields = []
        for name in dt.names:
            ft, offset = dt.fields[name][0], dt.fields[name][1]
            base = ft.base if ft.subdtype else ft
            fields.append(
                {"name": name, "offset": offset, "type": base.str, "count": int(np.prod(ft.shape))}
            )
        topics[topic] = {"size": dt.itemsize, "fields": fields}
    return {"version": RECORD_VERSION, "byte_order": "little", "topics": topics}


def schema_json() -> bytes:
    return json.dumps(schema(), indent=1).encode()


def dtype_from_schema(topic_schema: dict) -> np.dtype:
    """Rebuild a topic's numpy dtype from its schema entry (what a reader of a capture does)."""
    names, formats, offsets = [], [], []
    for f in topic_schema["fields"]:
        names.append(f["name"])
        formats.append((f["type"], (f["count"],)) if f["count"] > 1 else f["type"])
        offsets.append(f["offset"])
    return np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": topic_schema["size"]}
    )
