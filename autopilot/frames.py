"""Frame conversions between the inside and the wire, written once (DESIGN.md, Frames).

Inside: world ENU (x east, y north, z up), body FLU (x forward, y left, z up), ZYX Euler angles
as in the paper's eq. (9): ``R = Rz(yaw) Ry(pitch) Rx(roll)`` maps body vectors to the world.
On the wire: MAVLink's world NED and body FRD, with the same ZYX Euler convention.

Every attitude conversion goes through the rotation matrix (``R_ned_frd = T R_enu_flu F`` with
the constant axis maps ``T`` (ENU->NED) and ``F`` (FRD->FLU)); no Euler angle is ever converted
by flipping its sign by hand. Global positions use a local tangent plane around the home point:
PX4's azimuthal equidistant projection on a sphere, so that a ground station converting with
PX4's formulas sees the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numba import njit

from autopilot.kernel_views import matrix

#: ENU world vector -> NED world vector (swap x/y, negate z). Its own inverse.
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
NED_TO_ENU = ENU_TO_NED.T.copy()
#: FLU body vector -> FRD body vector (negate y and z). Its own inverse.
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])
FRD_TO_FLU = FLU_TO_FRD.T.copy()

EARTH_RADIUS_M = 6371000.0  #: the sphere of PX4's map projection


# --- rotations -----------------------------------------------------------------------------


def rot_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body-to-world rotation matrix of ZYX Euler angles, ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, sr * sp * cy - sy * cr, cr * sp * cy + sy * sr],
            [sy * cp, sr * sp * sy + cy * cr, cr * sp * sy - sr * cy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def euler_zyx(r: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a body-to-world rotation matrix; pitch in [-pi/2, pi/2]."""
    pitch = math.asin(max(-1.0, min(1.0, -float(r[2, 0]))))
    roll = math.atan2(float(r[2, 1]), float(r[2, 2]))
    yaw = math.atan2(float(r[1, 0]), float(r[0, 0]))
    return roll, pitch, yaw


def quat_from_rot(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    m00, m11, m22 = float(r[0, 0]), float(r[1, 1]), float(r[2, 2])
    trace = m00 + m11 + m22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x = 0.25 * s, (r[2, 1] - r[1, 2]) / s
        y, z = (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, x = (r[2, 1] - r[1, 2]) / s, 0.25 * s
        y, z = (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, x = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s
        y, z = 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, x = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s
        y, z = (r[1, 2] + r[2, 1]) / s, 0.25 * s
    q = (float(w), float(x), float(y), float(z))
    n = math.sqrt(sum(c * c for c in q))
    sign = 1.0 if q[0] >= 0.0 else -1.0
    return tuple(sign * c / n for c in q)  # type: ignore[return-value]


def rot_from_quat(q: tuple[float, float, float, float] | np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z); normalises it first."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rot_enu_flu_to_ned_frd(r_enu_flu: np.ndarray) -> np.ndarray:
    """The same attitude seen in NED/FRD: ``T R F`` (F maps FRD to FLU, T ENU to NED)."""
    return ENU_TO_NED @ r_enu_flu @ FRD_TO_FLU


def rot_ned_frd_to_enu_flu(r_ned_frd: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rot_enu_flu_to_ned_frd`."""
    return NED_TO_ENU @ r_ned_frd @ FLU_TO_FRD


def euler_enu_to_ned(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """ZYX Euler angles of the paper's frames -> ZYX Euler angles in NED/FRD (MAVLink)."""
    return euler_zyx(rot_enu_flu_to_ned_frd(rot_zyx(roll, pitch, yaw)))


def euler_ned_to_enu(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """ZYX Euler angles in NED/FRD -> ZYX Euler angles of the paper's frames."""
    return euler_zyx(rot_ned_frd_to_enu_flu(rot_zyx(roll, pitch, yaw)))


def quat_ned_frd(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """MAVLink attitude quaternion (w, x, y, z; FRD to NED) of the paper's Euler angles."""
    return quat_from_rot(rot_enu_flu_to_ned_frd(rot_zyx(roll, pitch, yaw)))


def yaw_enu_to_ned(yaw: float) -> float:
    """Heading of a level body: NED yaw (from north, clockwise) of an ENU yaw, in (-pi, pi]."""
    return euler_enu_to_ned(0.0, 0.0, yaw)[2]


def yaw_ned_to_enu(yaw: float) -> float:
    """ENU yaw (from east, counter-clockwise) of a NED heading, in (-pi, pi]."""
    return euler_ned_to_enu(0.0, 0.0, yaw)[2]


def yaw_rate_ned_to_enu(rate: float) -> float:
    """A rate about the world vertical: NED (about down) -> ENU (about up)."""
    return float((NED_TO_ENU @ np.array([0.0, 0.0, rate]))[2])


def yaw_rate_enu_to_ned(rate: float) -> float:
    """A rate about the world vertical: ENU (about up) -> NED (about down)."""
    return float((ENU_TO_NED @ np.array([0.0, 0.0, rate]))[2])


# --- vectors -------------------------------------------------------------------------------


def enu_to_ned(v: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """A world vector (position, velocity, acceleration) from ENU to NED."""
    return ENU_TO_NED @ np.asarray(v, dtype=float)


def ned_to_enu(v: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """A world vector from NED to ENU."""
    return NED_TO_ENU @ np.asarray(v, dtype=float)


def flu_to_frd(v: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """A body vector (angular rate, specific force) from FLU to FRD."""
    return FLU_TO_FRD @ np.asarray(v, dtype=float)


def frd_to_flu(v: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """A body vector from FRD to FLU."""
    return FRD_TO_FLU @ np.asarray(v, dtype=float)


def wrap_pi(angle: float) -> float:
    """The angle in (-pi, pi]."""
    a = math.fmod(angle + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


# --- local tangent plane <-> geodetic --------------------------------------------------------


class TangentPlane:
    """Local ENU tangent plane around a reference (home) point on a spherical earth.

    The horizontal mapping is PX4's azimuthal equidistant projection (``map_projection``), the
    vertical one ``alt = alt0 + up``.
    """

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        if not (-90.0 < lat_deg < 90.0 and -180.0 <= lon_deg <= 180.0 and math.isfinite(alt_m)):
            raise ValueError(f"invalid reference point {lat_deg}, {lon_deg}, {alt_m}")
        self.lat0, self.lon0, self.alt0 = float(lat_deg), float(lon_deg), float(alt_m)
        self._lat0r, self._lon0r = math.radians(lat_deg), math.radians(lon_deg)
        self._sin_lat0, self._cos_lat0 = math.sin(self._lat0r), math.cos(self._lat0r)

    def to_global(self, east: float, north: float, up: float) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL) of a point given in the plane (ENU metres)."""
        x_rad, y_rad = north / EARTH_RADIUS_M, east / EARTH_RADIUS_M
        c = math.hypot(x_rad, y_rad)
        if c > 0.0:
            sin_c, cos_c = math.sin(c), math.cos(c)
            lat = math.asin(cos_c * self._sin_lat0 + (x_rad * sin_c * self._cos_lat0) / c)
            lon = self._lon0r + math.atan2(
                y_rad * sin_c, c * self._cos_lat0 * cos_c - x_rad * self._sin_lat0 * sin_c
            )
        else:
            lat, lon = self._lat0r, self._lon0r
        lon_deg = (math.degrees(lon) + 180.0) % 360.0 - 180.0
        return math.degrees(lat), lon_deg, self.alt0 + up

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(east, north, up) metres in the plane of a geodetic point."""
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        cos_d_lon = math.cos(lon - self._lon0r)
        arg = self._sin_lat0 * sin_lat + self._cos_lat0 * cos_lat * cos_d_lon
        arg = max(-1.0, min(1.0, arg))
        c = math.acos(arg)
        k = c / math.sin(c) if abs(c) > 1e-12 else 1.0
        north = k * (self._cos_lat0 * sin_lat - self._sin_lat0 * cos_lat * cos_d_lon)
        east = k * cos_lat * math.sin(lon - self._lon0r)
        return east * EARTH_RADIUS_M, north * EARTH_RADIUS_M, alt_m - self.alt0


# --- the telemetry snapshot (compiled: it runs at the telemetry rates) ----------------------

#: Layout of ``wire_snapshot``'s output.
W_POS, W_VEL, W_EULER, W_QUAT, W_RATES = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 13), \
    slice(13, 16)
W_ROT = slice(16, 25)  #: the FRD-to-NED rotation matrix, row by row
W_LEN = 25


@njit(cache=True)
def wire_snapshot(state: np.ndarray, enu_to_ned: np.ndarray, frd_to_flu: np.ndarray,
                  out: np.ndarray) -> None:
    """Everything the telemetry needs of a state vector (autopilot.io layout), in wire frames:
    NED position and velocity, NED/FRD Euler angles and quaternion (w, x, y, z), FRD body
    rates, and the FRD-to-NED rotation matrix. The same matrices as the functions above
    (``T R F``), compiled, because this runs at the telemetry rates (hundreds per simulated
    second) and over every sample of a flight's log."""
    roll, pitch, yaw = state[6], state[7], state[8]
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    r00, r01, r02 = cy * cp, sr * sp * cy - sy * cr, cr * sp * cy + sy * sr
    r10, r11, r12 = sy * cp, sr * sp * sy + cy * cr, cr * sp * sy - sr * cy
    r20, r21, r22 = -sp, sr * cp, cr * cp
    # rn = (T R) F row by row, straight into out[W_ROT]: no 3x3 temporaries (three arrays
    # allocated per call cost more than the arithmetic).
    f = frd_to_flu
    for i in range(3):
        e0, e1, e2 = enu_to_ned[i, 0], enu_to_ned[i, 1], enu_to_ned[i, 2]
        t0 = e0 * r00 + e1 * r10 + e2 * r20
        t1 = e0 * r01 + e1 * r11 + e2 * r21
        t2 = e0 * r02 + e1 * r12 + e2 * r22
        for j in range(3):
            out[16 + 3 * i + j] = t0 * f[0, j] + t1 * f[1, j] + t2 * f[2, j]
    rn = matrix(out[16:25], 3, 3)
    for i in range(3):
        out[i] = enu_to_ned[i, 0] * state[0] + enu_to_ned[i, 1] * state[1] + \
            enu_to_ned[i, 2] * state[2]
        out[3 + i] = enu_to_ned[i, 0] * state[3] + enu_to_ned[i, 1] * state[4] + \
            enu_to_ned[i, 2] * state[5]
        # FLU -> FRD is the transpose of FRD -> FLU
        out[13 + i] = frd_to_flu[0, i] * state[9] + frd_to_flu[1, i] * state[10] + \
            frd_to_flu[2, i] * state[11]
    out[7] = math.asin(max(-1.0, min(1.0, -rn[2, 0])))
    out[6] = math.atan2(rn[2, 1], rn[2, 2])
    out[8] = math.atan2(rn[1, 0], rn[0, 0])
    trace = rn[0, 0] + rn[1, 1] + rn[2, 2]
    if trace > 0.0:
        k = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = 0.25 * k, (rn[2, 1] - rn[1, 2]) / k, (rn[0, 2] - rn[2, 0]) / k, \
            (rn[1, 0] - rn[0, 1]) / k
    elif rn[0, 0] > rn[1, 1] and rn[0, 0] > rn[2, 2]:
        k = 2.0 * math.sqrt(1.0 + rn[0, 0] - rn[1, 1] - rn[2, 2])
        w, x, y, z = (rn[2, 1] - rn[1, 2]) / k, 0.25 * k, (rn[0, 1] + rn[1, 0]) / k, \
            (rn[0, 2] + rn[2, 0]) / k
    elif rn[1, 1] > rn[2, 2]:
        k = 2.0 * math.sqrt(1.0 + rn[1, 1] - rn[0, 0] - rn[2, 2])
        w, x, y, z = (rn[0, 2] - rn[2, 0]) / k, (rn[0, 1] + rn[1, 0]) / k, 0.25 * k, \
            (rn[1, 2] + rn[2, 1]) / k
    else:
        k = 2.0 * math.sqrt(1.0 + rn[2, 2] - rn[0, 0] - rn[1, 1])
        w, x, y, z = (rn[1, 0] - rn[0, 1]) / k, (rn[0, 2] + rn[2, 0]) / k, \
            (rn[1, 2] + rn[2, 1]) / k, 0.25 * k
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    out[9], out[10], out[11], out[12] = w / n, x / n, y / n, z / n


def snapshot(state: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """:func:`wire_snapshot` of ``state`` (allocates ``out`` if not given)."""
    if out is None:
        out = np.zeros(W_LEN)
    wire_snapshot(np.asarray(state, dtype=np.float64), ENU_TO_NED, FRD_TO_FLU, out)
    return out


# --- positions with an altitude datum ------------------------------------------------------


class Datum(Enum):
    """What the height of a ``Position`` is measured from."""

    ORIGIN = "origin"  #: the local frame's origin (world z)
    HOME = "home"  #: the home position
    GROUND = "ground"  #: the ground the vehicle last stood on


@dataclass(frozen=True)
class Position:
    """A position in the local frame, ENU metres, NaN where not given; its height above
    ``datum``, resolved against home and the ground when it is flown to."""

    enu: np.ndarray
    datum: Datum = Datum.ORIGIN

    def resolve(self, home_z: float, ground_z: float) -> np.ndarray:
        """World ENU (NaN components stay NaN)."""
        out = np.array(self.enu, dtype=float)
        if self.datum is Datum.HOME:
            out[2] += home_z
        elif self.datum is Datum.GROUND:
            out[2] += ground_z
        return out


#: Which ENU component each NED component lands in (to carry "not given" across).
_ENU_AXIS_OF_NED = np.argmax(np.abs(NED_TO_ENU), axis=0)


def ned_to_enu_given(v_ned: np.ndarray) -> np.ndarray:
    """``ned_to_enu`` of a vector whose NaN components mean "not given": they stay NaN."""
    nan = np.isnan(v_ned)
    out = ned_to_enu(np.nan_to_num(v_ned))
    out[_ENU_AXIS_OF_NED[nan]] = np.nan
    return out
