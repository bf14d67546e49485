"""How each telemetry message is built: from one snapshot of the vehicle (``View``: the frame
conversions to NED, FRD and lat/lon done at most once), as (message class, constructor
arguments) so the link packs it without building the pymavlink object.

Arm configuration on the wire: ACTUATOR_OUTPUT_STATUS actuator[0..3] = rotor speeds [rad/s],
actuator[4..7] = arm angles sigma_1..4 [rad] (measured); SERVO_OUTPUT_RAW servo1..4 = rotors,
servo5..8 = arms, both as 1000-2000 us over their ranges; NAMED_VALUE_FLOAT "FOLD_CFG" = the
configuration id the arms are in (0 while moving or set one by one).

The sensor messages (HIGHRES_IMU, SCALED_IMU, SCALED_PRESSURE, GPS_RAW_INT) carry the sensor
models' readings when the world has them (a reading with t_us >= 0), as PX4 sends its sensors;
without them (the paper world) they are built from the exact state, as before.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from autopilot import frames
from autopilot import io as layout  # the sensor readings' layouts
from autopilot.atmosphere import isa_altitude, isa_pressure
from autopilot.io import (
    BAT_CONSUMED,
    BAT_CURRENT,
    BAT_REMAINING,
    BAT_VOLTAGE,
    OMEGA,
    SIGMA,
    STATE_LEN,
)
from autopilot.mavlink import identity
from autopilot.mavlink.dialect import mavlink
from autopilot.mavlink.link import Link
from autopilot.wire import FOLD_STATUS_NAME, SIGMA_MAX

if TYPE_CHECKING:
    from autopilot.io import GroundTruth
    from autopilot.modes.commander import Commander
    from autopilot.vehicle import Autopilot

M = mavlink
_NO_OFFSET = (0.0, 0.0, 0.0, 0.0)
_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY)
_PREARM = M.MAV_SYS_STATUS_PREARM_CHECK
_EXACT_FLAGS = (M.ESTIMATOR_ATTITUDE | M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_VELOCITY_VERT
                | M.ESTIMATOR_POS_HORIZ_REL | M.ESTIMATOR_POS_HORIZ_ABS
                | M.ESTIMATOR_POS_VERT_ABS)


class View:
    """One snapshot of the vehicle in wire units, each part computed at most once and only if
    a message needs it: the frame conversions (one compiled call), the geodetic position."""

    __slots__ = ("buffer", "t_us", "s", "commander", "_w", "_values", "_global", "boot_ms")

    def __init__(self, c: Commander, buffer: np.ndarray, t_us: int) -> None:
        self.buffer = buffer
        self.t_us = t_us
        self.commander = c
        self.s = c.sensors if c.sensors is not None else _ZERO_STATE
        self._w: np.ndarray | None = None
        self._values: list[float] | None = None
        self._global: tuple[float, float, float] | None = None
        self.boot_ms = (t_us // 1000) & 0xFFFFFFFF

    @property
    def w(self) -> np.ndarray:
        """``frames.wire_snapshot`` of the state (layout frames.W_*)."""
        if self._w is None:
            self._w = frames.snapshot(self.s, self.buffer)
        return self._w

    @property
    def values(self) -> list[float]:
        """``w`` as Python floats (what the messages are packed from), converted once."""
        if self._values is None:
            self._values = self.w.tolist()
        return self._values

    @property
    def global_pos(self) -> tuple[float, float, float]:
        if self._global is None:
            s = self.s
            self._global = self.commander.origin.to_global(float(s[0]), float(s[1]), float(s[2]))
        return self._global

    @property
    def heading_deg(self) -> float:
        return math.degrees(self.values[8]) % 360.0


_ZERO_STATE = np.zeros(STATE_LEN)


class MessageBuilders:
    """The builders of ``Telemetry``: message id -> builder of that message from a ``View``."""

    commander: Commander
    autopilot: Autopilot
    links: list[Link]
    load_permille: Callable[[], int]
    sysid: int
    boot_epoch_us: int
    battery_cells: Callable[[], int]
    truth: GroundTruth | None

    def _builders(self) -> dict[int, Callable[[View], mavlink.MAVLink_message]]:
        """The builder of each message id (and the readings and buffers they keep)."""
        self._battery = self.autopilot.sensors.battery.values  #: the battery monitor's reading
        self._mag = self.autopilot.sensors.mag.values  #: the magnetometer's reading, body FLU
        #: the sensor models' readings (t_us -1: the world has no such model)
        self._imu, self._baro = self.autopilot.sensors.imu, self.autopilot.sensors.baro
        self._gps = self.autopilot.sensors.gps
        self._ref_state = np.zeros(STATE_LEN)
        self._ref_wire = np.zeros(frames.W_LEN)
        self._prearm_next_us = 0
        self._prearm_ok = False
        self._truth_wire = np.zeros(frames.W_LEN)
        self._truth_last: tuple[int, np.ndarray] | None = None  #: (t_us, NED velocity) sent
        builders = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self._mission_current,
            M.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._position_target_local_ned,
            M.MAVLINK_MSG_ID_HIGHRES_IMU: self._highres_imu,
            M.MAVLINK_MSG_ID_SCALED_IMU: self._scaled_imu,
            M.MAVLINK_MSG_ID_SCALED_PRESSURE: self._scaled_pressure,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            M.MAVLINK_MSG_ID_ALTITUDE: self._altitude,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self._actuator_output_status,
            M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: self._fold_cfg,
            M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self._estimator_status,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda _w: identity.autopilot_version(
                self.sysid),
            300: lambda _w: identity.protocol_version(),  # PROTOCOL_VERSION (dialect extra)
        }
        if self.truth is not None:
            builders[M.MAVLINK_MSG_ID_SIM_STATE] = self._sim_state
        return builders

    def _heartbeat(self, w: View) -> mavlink.MAVLink_message:
        c = w.commander
        return identity.heartbeat(c.custom_mode, c.main, c.armed, c.in_failsafe, c.crashed)

    def _thrust_ratio(self) -> float:
        ap = self.autopilot
        af = ap.airframe
        return float(ap.last.u[0]) / (af.mass * af.g)

    def _sys_status(self, w: View) -> Fields:
        c, bat = w.commander, self._battery
        if w.t_us >= self._prearm_next_us:  # the check evaluates the allocation: not per sample
            self._prearm_next_us = w.t_us + 200_000
            self._prearm_ok = c.prearm_problem() is None
        health = _SENSORS | (_PREARM if self._prearm_ok else 0)
        rx = sum(link.stats.rx_messages for link in self.links)
        dropped = sum(link.stats.rx_dropped for link in self.links)
        drop_rate = int(10000 * dropped / (rx + dropped)) if rx + dropped else 0
        return _fields(M.MAVLink_sys_status_message, _SENSORS | _PREARM, _SENSORS | _PREARM,
                       health, min(int(self.load_permille()), 1000),
                       int(bat[BAT_VOLTAGE] * 1000), int(bat[BAT_CURRENT] * 100),
                       int(bat[BAT_REMAINING] * 100),
                       min(drop_rate, 10000), min(dropped, 65535), 0, 0, 0, 0)

    def _system_time(self, w: View) -> Fields:
        return _fields(M.MAVLink_system_time_message, self.boot_epoch_us + w.t_us, w.boot_ms)

    def _gps_raw_int(self, w: View) -> Fields:
        if self._gps.t_us >= 0:
            return self._gps_raw_int_of_receiver()
        lat, lon, alt = w.global_pos
        x = w.values
        return self._gps_raw_int_fields(w.t_us, M.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, x[3], x[4],
                                        12, 500, 800)

    def _gps_raw_int_of_receiver(self) -> Fields:
        """GPS_RAW_INT of the receiver's last solution (its accuracy as h_acc / v_acc)."""
        g, lo = self._gps.values.tolist(), layout
        vn, ve = g[lo.GPS_VEL_NED.start], g[lo.GPS_VEL_NED.start + 1]
        return self._gps_raw_int_fields(self._gps.t_us, int(g[lo.GPS_FIX]), g[lo.GPS_LAT],
                                        g[lo.GPS_LON], g[lo.GPS_ALT], vn, ve, int(g[lo.GPS_SATS]),
                                        int(g[lo.GPS_EPH] * 1000), int(g[lo.GPS_EPV] * 1000))

    @staticmethod
    def _gps_raw_int_fields(t_us: int, fix: int, lat: float, lon: float, alt: float, vn: float,
                            ve: float, sats: int, h_acc_mm: int, v_acc_mm: int) -> Fields:
        speed = math.hypot(vn, ve)
        cog = int(math.degrees(math.atan2(ve, vn)) % 360.0 * 100) if speed > 0.2 else 65535
        alt_mm = int(round(alt * 1000))
        return _fields(M.MAVLink_gps_raw_int_message, t_us, fix,
                       int(round(lat * 1e7)), int(round(lon * 1e7)), alt_mm, 80, 120,
                       int(speed * 100), cog, sats, alt_mm, h_acc_mm, v_acc_mm, 200, 0, 0)

    def _attitude(self, w: View) -> Fields:
        x = w.values
        return _fields(M.MAVLink_attitude_message, w.boot_ms, x[6], x[7], x[8], x[13], x[14],
                       x[15])

    def _attitude_quaternion(self, w: View) -> Fields:
        x = w.values
        return _fields(M.MAVLink_attitude_quaternion_message, w.boot_ms, x[9], x[10], x[11],
                       x[12], x[13], x[14], x[15], _NO_OFFSET)

    def _local_position_ned(self, w: View) -> Fields:
        x = w.values
        return _fields(M.MAVLink_local_position_ned_message, w.boot_ms, x[0], x[1], x[2], x[3],
                       x[4], x[5])

    def _global_position_int(self, w: View) -> Fields:
        lat, lon, alt = w.global_pos
        v = w.values[3:6]
        rel = float(w.s[2]) - float(w.commander.home[2])
        return _fields(M.MAVLink_global_position_int_message, w.boot_ms, int(round(lat * 1e7)),
                       int(round(lon * 1e7)), int(round(alt * 1000)), int(round(rel * 1000)),
                       _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100),
                       int(w.heading_deg * 100) % 36000)

    def _servo_output_raw(self, w: View) -> Fields:
        s, af = w.s, self.autopilot.airframe
        motors = [_pwm(x / af.omega_max) for x in s[OMEGA].tolist()]
        arms = [_pwm(x / SIGMA_MAX) for x in s[SIGMA].tolist()]
        return _fields(M.MAVLink_servo_output_raw_message, w.t_us & 0xFFFFFFFF, 0, *motors,
                       *arms)

    def _mission_current(self, w: View) -> Fields:
        c = w.commander
        m = c.mission
        active = c.mission_active
        return _fields(M.MAVLink_mission_current_message, m.seq, len(m.items), m.state,
                       int(active))

    def _vfr_hud(self, w: View) -> Fields:
        v = w.values[3:6]
        speed = math.hypot(v[0], v[1])
        throttle = int(min(max(self._thrust_ratio() * 50.0, 0.0), 100.0))
        return _fields(M.MAVLink_vfr_hud_message, speed, speed, int(w.heading_deg) % 360,
                       throttle, w.global_pos[2], -v[2])

    def _position_target_local_ned(self, w: View) -> Fields:
        ref = self.autopilot.last.ref
        st = self._ref_state
        st[0:6] = ref[0:6]  # position and velocity in the state's slots
        st[8] = ref[9]  # the yaw as a level attitude
        x = frames.snapshot(st, self._ref_wire).tolist()
        a = (frames.ENU_TO_NED @ ref[6:9]).tolist()
        rate = frames.yaw_rate_enu_to_ned(float(ref[10]))
        return _fields(M.MAVLink_position_target_local_ned_message, w.boot_ms,
                       M.MAV_FRAME_LOCAL_NED, 0, x[0], x[1], x[2], x[3], x[4], x[5], a[0], a[1],
                       a[2], x[8], rate)

    def _imu_frd(self, w: View) -> tuple[list[float], list[float]]:
        """Specific force [m/s^2] and body rates [rad/s], FRD: the IMU's reading, or without
        one the exact rates and the force the rotors (or, at rest, the ground) exert."""
        if self._imu.t_us >= 0:
            v = self._imu.values
            return (frames.flu_to_frd(v[layout.IMU_ACCEL]).tolist(),
                    frames.flu_to_frd(v[layout.IMU_GYRO]).tolist())
        c = w.commander
        x = w.values
        r2 = x[22:25]  # last row of the FRD -> NED rotation
        if c.landed or not c.armed:
            # at rest the ground holds the vehicle up: specific force = R^T (0, 0, -g)
            f = [-c.g * r2[0], -c.g * r2[1], -c.g * r2[2]]
        else:
            f = frames.flu_to_frd((0.0, 0.0, float(self.autopilot.last.u[0]) / c.mass)).tolist()
        return f, x[13:16]

    def _air(self, w: View) -> tuple[float, float, float]:
        """Static pressure [hPa], its altitude [m AMSL] and the temperature [degC]: the
        barometer's reading, or without one the standard atmosphere at the exact altitude."""
        if self._baro.t_us >= 0:
            pressure = float(self._baro.values[layout.BARO_PRESSURE])
            return (pressure * 0.01, isa_altitude(pressure),
                    float(self._baro.values[layout.BARO_TEMPERATURE]))
        alt = w.global_pos[2]
        return isa_pressure(alt) * 0.01, alt, 20.0 - 0.0065 * alt

    def _highres_imu(self, w: View) -> Fields:
        f, rates = self._imu_frd(w)
        mag = frames.flu_to_frd(self._mag).tolist()
        pressure, alt, temperature = self._air(w)
        return _fields(M.MAVLink_highres_imu_message, w.t_us, f[0], f[1], f[2], rates[0],
                       rates[1], rates[2], mag[0], mag[1], mag[2], pressure, 0.0, alt,
                       temperature, 0x1FFF, 0)

    def _scaled_imu(self, w: View) -> Fields:
        f, rates = self._imu_frd(w)
        mag = frames.flu_to_frd(self._mag).tolist()
        _, _, temperature = self._air(w)
        return _fields(M.MAVLink_scaled_imu_message, w.boot_ms,
                       *[_i16(a / _G0 * 1000.0) for a in f], *[_i16(r * 1000.0) for r in rates],
                       *[_i16(m * 1000.0) for m in mag], _i16(temperature * 100.0))

    def _scaled_pressure(self, w: View) -> Fields:
        pressure, _, temperature = self._air(w)
        return _fields(M.MAVLink_scaled_pressure_message, w.boot_ms, pressure, 0.0,
                       _i16(temperature * 100.0), 0)

    def _battery_status(self, w: View) -> Fields:
        bat, n = self._battery, self.battery_cells()
        cells = [int(bat[BAT_VOLTAGE] / n * 1000)] * n + [65535] * (10 - n)
        return _fields(M.MAVLink_battery_status_message, 0, M.MAV_BATTERY_FUNCTION_ALL,
                       M.MAV_BATTERY_TYPE_LIPO, 32767, cells, int(bat[BAT_CURRENT] * 100),
                       int(bat[BAT_CONSUMED]), -1, int(bat[BAT_REMAINING] * 100), 0,
                       M.MAV_BATTERY_CHARGE_STATE_OK)

    def _altitude(self, w: View) -> Fields:
        amsl = w.global_pos[2]
        z, c = float(w.s[2]), w.commander
        height = z - c.ground_z
        return _fields(M.MAVLink_altitude_message, w.t_us, amsl, amsl, z,
                       z - float(c.home[2]), height, height)

    def _home_position(self, w: View) -> Fields:
        c = w.commander
        lat, lon, alt = c.home_global()
        p = frames.enu_to_ned(c.home).tolist()
        q = list(frames.quat_ned_frd(0.0, 0.0, c.home_yaw))
        return _fields(M.MAVLink_home_position_message, int(round(lat * 1e7)),
                       int(round(lon * 1e7)), int(round(alt * 1000)), p[0], p[1], p[2], q,
                       0.0, 0.0, 0.0, w.t_us)

    def _extended_sys_state(self, w: View) -> Fields:
        return _fields(M.MAVLink_extended_sys_state_message, M.MAV_VTOL_STATE_UNDEFINED,
                       w.commander.landed_state)

    def _actuator_output_status(self, w: View) -> Fields:
        s = w.s
        values = s[OMEGA].tolist() + s[SIGMA].tolist() + _ZERO24
        return _fields(M.MAVLink_actuator_output_status_message, w.t_us, 0xFF, values)

    def _estimator_status(self, w: View) -> Fields:
        """The EKF's innovation test ratios (innovation^2 / (gate^2 variance): above 1 the
        measurement was rejected), accuracies and flags; on the exact state, a perfect
        solution."""
        ekf = self.autopilot.ekf
        if ekf is None:
            return _fields(M.MAVLink_estimator_status_message, w.t_us, _EXACT_FLAGS,
                           0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        r = ekf.ratios.tolist()
        horiz, vert = ekf.accuracy()
        return _fields(M.MAVLink_estimator_status_message, w.t_us, ekf.flags,
                       r[0], r[1], r[2], r[3], 0.0, 0.0, horiz, vert)

    def _sim_state(self, w: View) -> Fields:
        """The simulator's truth, as ArduPilot's SITL sends it: attitude (quaternion and
        Euler, NED/FRD), body rates and specific force (FRD; the mean acceleration since the
        last SIM_STATE, gravity taken out as an accelerometer would), WGS84 position and the
        NED velocity; the standard deviations are 0 (the truth)."""
        truth = self.truth
        x = frames.snapshot(truth.state, self._truth_wire)
        t, v = w.t_us, x[frames.W_VEL].copy()
        last, self._truth_last = self._truth_last, (t, v)
        accel = (v - last[1]) / ((t - last[0]) * 1e-6) if last and t > last[0] else np.zeros(3)
        accel[2] -= truth.gravity  # NED: down is +, an accelerometer at rest reads -g
        f = (x[frames.W_ROT].reshape(3, 3).T @ accel).tolist()
        s = truth.state
        lat, lon, alt = self.commander.origin.to_global(float(s[0]), float(s[1]), float(s[2]))
        q, e, r, vel = (x[frames.W_QUAT].tolist(), x[frames.W_EULER].tolist(),
                        x[frames.W_RATES].tolist(), v.tolist())
        return _fields(M.MAVLink_sim_state_message, *q, *e, *f, *r, lat, lon, alt, 0.0, 0.0,
                       *vel, int(round(lat * 1e7)), int(round(lon * 1e7)))

    def _fold_cfg(self, w: View) -> Fields:
        return _fields(M.MAVLink_named_value_float_message, w.boot_ms, _FOLD_NAME,
                       float(self.autopilot.morphing.current_config))


Fields = tuple  #: (pymavlink message class, constructor arguments)
_G0 = 9.80665  #: standard gravity: SCALED_IMU's accelerations are in milli-g
_ZERO24 = [0.0] * 24
_FOLD_NAME = FOLD_STATUS_NAME.encode()


def _fields(cls: type, *args: object) -> tuple[type, tuple]:
    """A message as (class, constructor arguments): the link packs it without building the
    pymavlink object (the telemetry's hot path)."""
    return cls, args


def _i16(x: float) -> int:
    return int(max(-32768, min(32767, round(x))))


def _pwm(share: float) -> int:
    return int(1000 + 1000 * max(0.0, min(1.0, share)))
