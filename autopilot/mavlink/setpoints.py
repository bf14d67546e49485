"""Offboard setpoints from the wire (SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT) to the
commander's world-ENU ``Setpoint``, honouring type_mask per field and the coordinate frame;
SET_ATTITUDE_TARGET to an ``AttitudeSetpoint`` as PX4 reads it: the attitude quaternion with
the thrust unless ATTITUDE_IGNORE, else all three body rates with the thrust.

Frames: LOCAL_NED (origin), LOCAL_OFFSET_NED (offset from the current position), BODY_NED,
BODY_OFFSET_NED and BODY_FRD (offsets and velocities along the current heading, as PX4 treats
them); for the global message GLOBAL(_INT) (AMSL), GLOBAL_RELATIVE_ALT(_INT) (above home) and
GLOBAL_TERRAIN_ALT(_INT) (above the ground). Returns the setpoint or the reason it is refused.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot import frames
from autopilot.mavlink.dialect import mavlink as M
from autopilot.mavlink.positions import GLOBAL_FRAMES, global_position, within_range
from autopilot.modes.commander import Commander
from autopilot.modes.offboard import AttitudeSetpoint, Setpoint
from autopilot.wire import MAX_DISTANCE_M

IGNORE_X, IGNORE_Y, IGNORE_Z = (M.POSITION_TARGET_TYPEMASK_X_IGNORE,
                                M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
                                M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
IGNORE_VX, IGNORE_VY, IGNORE_VZ = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE,
                                   M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
                                   M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
IGNORE_AX, IGNORE_AY, IGNORE_AZ = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE,
                                   M.POSITION_TARGET_TYPEMASK_AY_IGNORE,
                                   M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
IGNORE_YAW = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
IGNORE_YAW_RATE = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE

LOCAL_FRAMES = {M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD}
BODY_FRAMES = {M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD}


def _take(values: tuple[float, float, float], mask: int, bits: tuple[int, int, int],
          what: str) -> tuple[np.ndarray, str | None]:
    """The fields the type_mask uses (NaN for ignored ones); an error if a used one is not a
    finite number."""
    out = np.full(3, np.nan)
    for i, (v, b) in enumerate(zip(values, bits, strict=True)):
        if mask & b:
            continue
        if not math.isfinite(v):
            return out, f"{what} not finite"
        out[i] = float(v)
    return out, None


def _common(m, mask: int) -> tuple[np.ndarray, np.ndarray, float | None, float | None, str | None]:
    vel, err_v = _take((m.vx, m.vy, m.vz), mask, (IGNORE_VX, IGNORE_VY, IGNORE_VZ), "velocity")
    acc, err_a = _take((m.afx, m.afy, m.afz), mask, (IGNORE_AX, IGNORE_AY, IGNORE_AZ),
                       "acceleration")
    yaw = None if mask & IGNORE_YAW else float(m.yaw)
    rate = None if mask & IGNORE_YAW_RATE else float(m.yaw_rate)
    err = err_v or err_a
    for name, v in (("yaw", yaw), ("yaw rate", rate)):
        if err is None and v is not None and not math.isfinite(v):
            err = f"{name} not finite"
    return vel, acc, yaw, rate, err


def _heading_to_ned(v: np.ndarray, heading_ned: float) -> np.ndarray:
    """A vector along the current heading (x forward, y right, z down) into NED."""
    out = np.array(v, dtype=float)
    nan = np.isnan(out)
    r = frames.rot_zyx(0.0, 0.0, heading_ned)
    out = r @ np.nan_to_num(out)
    if nan[0] and nan[1]:
        out[0:2] = np.nan
    if nan[2]:
        out[2] = np.nan
    return out


_to_enu = frames.ned_to_enu_given


def from_local_ned(m, c: Commander, t_us: int) -> tuple[Setpoint | None, str | None]:
    """SET_POSITION_TARGET_LOCAL_NED -> Setpoint (None and the reason when refused)."""
    frame, mask = m.coordinate_frame, m.type_mask
    if frame not in LOCAL_FRAMES:
        return None, f"Offboard: frame {frame} not supported"
    vel, acc, yaw, rate, err = _common(m, mask)
    if err is not None:
        return None, f"Offboard: {err}"
    pos, err = _take((m.x, m.y, m.z), mask, (IGNORE_X, IGNORE_Y, IGNORE_Z), "position")
    if err is not None:
        return None, f"Offboard: {err}"
    s = c.sensors
    here_ned = frames.enu_to_ned(s[0:3]) if s is not None else np.zeros(3)
    heading = frames.euler_enu_to_ned(s[6], s[7], s[8])[2] if s is not None else 0.0
    if frame in BODY_FRAMES:
        pos = _heading_to_ned(pos, heading) + here_ned
        vel = _heading_to_ned(vel, heading)
        acc = _heading_to_ned(acc, heading)
    elif frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
        pos = pos + here_ned
    if not within_range(pos):
        return None, f"Offboard: position more than {MAX_DISTANCE_M / 1000:g} km from the origin"
    return Setpoint(t_us, _to_enu(pos), _to_enu(vel), _to_enu(acc),
                    None if yaw is None else frames.yaw_ned_to_enu(yaw),
                    None if rate is None else frames.yaw_rate_ned_to_enu(rate)), None


def from_global_int(m, c: Commander, t_us: int) -> tuple[Setpoint | None, str | None]:
    """SET_POSITION_TARGET_GLOBAL_INT -> Setpoint."""
    frame, mask = m.coordinate_frame, m.type_mask
    if frame not in GLOBAL_FRAMES:
        return None, f"Offboard: frame {frame} not supported"
    vel, acc, yaw, rate, err = _common(m, mask)
    if err is not None:
        return None, f"Offboard: {err}"
    latlon_given = not (mask & IGNORE_X or mask & IGNORE_Y)
    lat, lon = (m.lat_int * 1e-7, m.lon_int * 1e-7) if latlon_given else (math.nan, math.nan)
    alt = math.nan
    if not mask & IGNORE_Z:
        if not math.isfinite(m.alt):
            return None, "Offboard: altitude not finite"
        alt = m.alt
    position, err = global_position(frame, lat, lon, alt, c.origin)
    if position is None:
        return None, f"Offboard: {err}"
    pos = position.resolve(float(c.home[2]), c.ground_z)
    return Setpoint(t_us, pos, _to_enu(vel), _to_enu(acc),
                    None if yaw is None else frames.yaw_ned_to_enu(yaw),
                    None if rate is None else frames.yaw_rate_ned_to_enu(rate)), None


#: ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET (bit 5: use thrust_body), newer than this pymavlink.
THRUST_BODY_SET = 1 << 5
RATE_IGNORE = (M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
               | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
               | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)


def from_attitude_target(m, c: Commander, t_us: int) -> tuple[AttitudeSetpoint | None,
                                                                str | None]:
    """SET_ATTITUDE_TARGET -> AttitudeSetpoint (None and the reason when refused)."""
    ctl = c.ap.controller
    if not ctl.attitude_setpoints:
        return None, (f"Offboard: controller {ctl.name} does not fly attitude setpoints "
                      "(st and backstepping do)")
    mask = m.type_mask
    if mask & M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
        last = c.attitude_target.sp if c.attitude_target is not None else None
        if last is None:
            return None, "Offboard: attitude setpoint without thrust"
        thrust = last.thrust
    elif mask & THRUST_BODY_SET:
        thrust = -float(m.thrust_body[2])
    else:
        thrust = float(m.thrust)
    if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
        return None, "Offboard: thrust not in 0..1"
    if not mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        q = [float(v) for v in m.q]
        norm = math.sqrt(sum(v * v for v in q)) if all(math.isfinite(v) for v in q) else 0.0
        if not 0.5 <= norm <= 1.5:
            return None, "Offboard: attitude quaternion not a rotation"
        attitude = frames.euler_zyx(frames.rot_ned_frd_to_enu_flu(frames.rot_from_quat(q)))
        return AttitudeSetpoint(t_us, thrust, attitude=attitude), None
    if mask & RATE_IGNORE:
        return None, "Offboard: attitude ignored, body rates incomplete"
    rates = (float(m.body_roll_rate), float(m.body_pitch_rate), float(m.body_yaw_rate))
    if not all(math.isfinite(v) for v in rates):
        return None, "Offboard: body rates not finite"
    p, q, r = frames.frd_to_flu(rates)
    return AttitudeSetpoint(t_us, thrust, rates=(float(p), float(q), float(r))), None
