"""The on-board estimator: the error-state EKF of ``kernel`` fed from the sensor input, and the
rest of the state the controllers fly on.

Per tick (``update``): a new IMU sample is integrated (one compiled call, which also writes
the output); a new GNSS, barometer, magnetometer or motion-capture sample is fused. The arm
angles come from the servo potentiometers, their rates from a low-passed difference; the rotor
speeds are the last commanded ones (an ESC with telemetry would report them; this airframe's
ESCs are taken to follow their command). The filter starts once it has an IMU sample, a
heading source (magnetometer or vision yaw) and a position (a GNSS 3D fix with EKF2_REQ_EPH
and EKF2_REQ_NSATS met, or vision); before that the output stays at zero and arming is refused.

The status (``status``) is ESTIMATOR_STATUS's: innovation test ratios, accuracies and
ESTIMATOR_STATUS_FLAGS; ``prearm_problem`` is PX4's estimator check (estimatorCheck.cpp).
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.estimation import kernel as k
from autopilot.estimation.params import (
    DECL_GEO,
    EV_HPOS,
    EV_VPOS,
    EV_YAW,
    GPS_ALT,
    GPS_HPOS,
    GPS_VEL,
    MAG_NONE,
)
from autopilot.frames import TangentPlane
from autopilot.geomag import declination
from autopilot.io import (
    BARO_PRESSURE,
    GPS_EPH,
    GPS_EPV,
    GPS_FIX,
    GPS_LAT,
    GPS_LON,
    GPS_SATS,
    GPS_VEL_NED,
    IMU_ACCEL,
    IMU_GYRO,
    OMEGA,
    VISION_EULER,
    VISION_POS,
    SensorInput,
)
from autopilot.io import GPS_ALT as R_ALT
from autopilot.params import ParamTable
from autopilot.wire import DEFAULT_HOME

#: GPS_FIX_TYPE_3D_FIX: the least fix the filter uses.
FIX_3D = 3
#: ESTIMATOR_STATUS_FLAGS (MAVLink common.xml).
FLAG_ATTITUDE, FLAG_VEL_HORIZ, FLAG_VEL_VERT = 1, 2, 4
FLAG_POS_HORIZ_REL, FLAG_POS_HORIZ_ABS, FLAG_POS_VERT_ABS = 8, 16, 32
FLAG_CONST_POS_MODE, FLAG_GPS_GLITCH = 128, 1024
#: A source counts as aiding while it was fused within this time [us].
AIDING_TIMEOUT_US = 1_000_000
#: Tilt alignment: roll plus pitch error variance below (3 deg)^2, as PX4's
#: (ekf2/EKF/control.cpp, tilt_align).
TILT_ALIGN_VAR = math.radians(3.0) ** 2
#: Heading alignment: yaw error standard deviation below this [rad].
YAW_ALIGN_SD = math.radians(10.0)
#: Initial standard deviations: attitude tilt and yaw [rad], velocity [m/s].
INIT_TILT_SD, INIT_YAW_SD, INIT_VEL_SD = math.radians(5.0), math.radians(15.0), 0.5
#: IMU samples averaged for the initial tilt.
INIT_IMU_SAMPLES = 50
#: Standard atmosphere (ISA), as PX4's baro height: h = H (1 - (p / p0)^n).
ISA_P0, ISA_H, ISA_N = 101325.0, 44330.77, 0.190263
# Status ratios, in ESTIMATOR_STATUS's order.
R_VEL, R_POS_H, R_POS_V, R_MAG, R_LEN = 0, 1, 2, 3, 4


def baro_height(pressure_pa: float) -> float:
    """Pressure altitude of the standard atmosphere [m]."""
    return ISA_H * (1.0 - (pressure_pa / ISA_P0) ** ISA_N)


class Ekf:
    """The error-state EKF and the output state (``out``, autopilot.io state layout)."""

    def __init__(self, params: ParamTable, gravity: float,
                 origin: TangentPlane | None = None) -> None:
        self.params = params
        self.gravity = float(gravity)
        #: The local frame's origin (the commander's): GNSS positions are taken into it.
        self.origin = origin or TangentPlane(*DEFAULT_HOME)
        self.block = np.zeros(k.B_LEN)  #: everything the compiled filter keeps (kernel.B_*)
        b = self.block
        self.x = b[k.B_X:k.B_P]
        self.P = b[k.B_P:k.B_DX].reshape((k.E_LEN, k.E_LEN))
        self.noise = b[k.B_NOISE:k.B_META]
        self.out = b[k.B_OUT:k.B_HIST]  #: the state the controllers fly on
        self.x[k.X_Q] = 1.0
        self.ratios = np.zeros(R_LEN)  #: latest innovation test ratios (R_* order)
        self._vec_ratios = np.zeros(3)
        self._zvu = np.zeros(9)  #: a vector measurement: value, variance, use (3 each)
        self.initialised = False
        self.gps_rejected = False  #: the last GNSS position failed its gate
        self._sources: list | None = None  #: (reading, fusion) of each aiding sensor
        self._last_t = [-1, -1, -1, -1]  #: time of the last sample taken of each source
        self._imu_t = self._arms_t = -1
        self._fused = {"vel": -1, "pos_h": -1, "pos_v": -1, "yaw": -1, "pos_h_abs": -1}
        self._imu_sum = np.zeros(3)
        self._imu_n = 0
        self._baro_offset: float | None = None
        #: The World Magnetic Model's declination at the first usable GNSS fix [rad].
        self.geo_declination: float | None = None
        self._rate_alpha = 1.0
        self._arm_cutoff = 30.0
        self._t_us = -1
        self._settings()
        params.subscribe(self._on_param)

    # -- parameters -------------------------------------------------------------------------

    def _on_param(self, name: str, value: float) -> None:
        if name.startswith(("EKF2_", "IMU_", "ARM_RATE")):
            self._settings()

    def _settings(self) -> None:
        p = self.params
        n = self.noise
        n[k.N_GYR], n[k.N_ACC] = p["EKF2_GYR_NOISE"], p["EKF2_ACC_NOISE"]
        n[k.N_GYR_B], n[k.N_ACC_B] = p["EKF2_GYR_B_NOISE"], p["EKF2_ACC_B_NOISE"]
        n[k.N_PREDICT_S], n[k.N_GRAVITY] = p["EKF2_PREDICT_US"] * 1e-6, self.gravity
        cutoff = p["IMU_GYRO_CUTOFF"]
        self._rate_alpha = 1.0 if cutoff <= 0.0 else lowpass_alpha(cutoff, 1e-3)
        self._arm_cutoff = p["ARM_RATE_CUTOFF"]

    # -- the tick ---------------------------------------------------------------------------

    def update(self, t_us: int, sensors: SensorInput, omega_cmd: np.ndarray) -> None:
        """Take in the samples that are new since the last tick; ``out`` is then the state."""
        self._t_us = t_us
        imu = sensors.imu
        if imu.t_us != self._imu_t and imu.t_us >= 0:
            dt = 1e-3 if self._imu_t < 0 else (imu.t_us - self._imu_t) * 1e-6
            self._imu_t = imu.t_us
            if self.initialised:
                k.tick(self.block, imu.values, imu.t_us, dt, self._rate_alpha)
            else:
                self._imu_sum += imu.values[IMU_ACCEL]
                self._imu_n += 1
        if self._sources is None:
            self._sources = [(sensors.gps, self._fuse_gps), (sensors.baro, self._fuse_baro),
                             (sensors.mag, self._fuse_mag), (sensors.vision, self._fuse_vision)]
        last = self._last_t
        fused = False
        for i, (reading, fuse) in enumerate(self._sources):
            if reading.t_us != last[i] and reading.t_us >= 0:
                last[i] = reading.t_us
                if not self.initialised:
                    self._try_start(sensors)
                if self.initialised:
                    fuse(reading.t_us, reading.values)
                    fused = True
        if fused:
            k.write_output(self.x, imu.values[IMU_GYRO], 0.0, self.out)
        if sensors.arms.t_us != self._arms_t:
            self._arms(sensors)
        self.out[OMEGA] = omega_cmd

    def _arms(self, sensors: SensorInput) -> None:
        arms = sensors.arms
        if arms.t_us < 0:
            return
        prev, self._arms_t = self._arms_t, arms.t_us
        dt = (arms.t_us - prev) * 1e-6 if prev >= 0 else 0.0
        alpha = lowpass_alpha(self._arm_cutoff, dt) if dt > 0.0 else 0.0
        k.arm_output(self.out, arms.values, dt, alpha)

    # -- start ------------------------------------------------------------------------------

    def _gps_usable(self, g: np.ndarray) -> bool:
        p = self.params
        return (g[GPS_FIX] >= FIX_3D and g[GPS_EPH] <= p["EKF2_REQ_EPH"]
                and g[GPS_SATS] >= p["EKF2_REQ_NSATS"])

    def _declination(self) -> float:
        """The declination the heading is taken with [rad]: the look-up's once there is a
        fix (EKF2_DECL_TYPE bit 0), EKF2_MAG_DECL otherwise."""
        if self.geo_declination is not None and int(self.params["EKF2_DECL_TYPE"]) & DECL_GEO:
            return self.geo_declination
        return math.radians(self.params["EKF2_MAG_DECL"])

    def _look_up_declination(self, g: np.ndarray) -> None:
        if self.geo_declination is None:
            self.geo_declination = declination(g[GPS_LAT], g[GPS_LON], g[R_ALT])

    def _try_start(self, sensors: SensorInput) -> None:
        """Start when tilt, heading and position sources all have a sample."""
        p = self.params
        ev = int(p["EKF2_EV_CTRL"])
        use_vision = bool(ev & (EV_HPOS | EV_VPOS)) and sensors.vision.t_us >= 0
        use_gps = (int(p["EKF2_GPS_CTRL"]) & GPS_HPOS and sensors.gps.t_us >= 0
                   and self._gps_usable(sensors.gps.values))
        yaw_vision = bool(ev & EV_YAW) and sensors.vision.t_us >= 0
        yaw_mag = int(p["EKF2_MAG_TYPE"]) != MAG_NONE and sensors.mag.t_us >= 0
        if self._imu_n < INIT_IMU_SAMPLES or not (use_vision or use_gps) \
                or not (yaw_vision or yaw_mag):
            return
        f = self._imu_sum / self._imu_n
        roll, pitch = math.atan2(f[1], f[2]), math.atan2(-f[0], math.hypot(f[1], f[2]))
        x = self.x
        x[:] = 0.0
        k.quat_from_euler(roll, pitch, 0.0, x[k.X_Q:k.X_BG])
        if use_gps:
            self._look_up_declination(sensors.gps.values)
        if yaw_vision:
            yaw = float(sensors.vision.values[VISION_EULER][2])
        else:
            yaw = k.mag_yaw(sensors.mag.values, x, self._declination())
        k.quat_from_euler(roll, pitch, yaw, x[k.X_Q:k.X_BG])
        if use_vision:
            x[k.X_P:k.X_V] = sensors.vision.values[VISION_POS]
            pos_sd = p["EKF2_EVP_NOISE"]
        else:
            g = sensors.gps.values
            x[k.X_P:k.X_V] = self.origin.to_local(g[GPS_LAT], g[GPS_LON], g[R_ALT])
            vn, ve, vd = g[GPS_VEL_NED]
            x[k.X_V:k.X_Q] = ve, vn, -vd
            pos_sd = max(p["EKF2_GPS_P_NOISE"], g[GPS_EPH])
        b = self.block
        b[k.B_P:k.B_HIST] = 0.0  # covariance, error, accumulator ... output
        b[k.B_HIST_T:] = -1.0
        self._settings()  # the noise settings again
        sd = [pos_sd] * 3 + [INIT_VEL_SD] * 3 + [INIT_TILT_SD, INIT_TILT_SD, INIT_YAW_SD] \
            + [p["EKF2_GBIAS_INIT"]] * 3 + [p["EKF2_ABIAS_INIT"]] * 3
        self.P[np.diag_indices(k.E_LEN)] = np.square(sd)
        self._baro_offset = None
        self.initialised = True
        # dt 0: the history's first row and the output (body rates unfiltered)
        k.tick(b, sensors.imu.values, sensors.imu.t_us, 0.0, 1.0)

    # -- fusion -----------------------------------------------------------------------------

    def _vector(self, t_meas: int, first: int, gate: float) -> None:
        k.fuse_vector_block(self.block, t_meas, first, self._zvu, gate, self._vec_ratios)

    def _fuse_gps(self, t_us: int, g: np.ndarray) -> None:
        p = self.params
        bits = int(p["EKF2_GPS_CTRL"])
        if not self._gps_usable(g) or not bits:
            return
        self._look_up_declination(g)
        t_meas = t_us - round(p["EKF2_GPS_DELAY"] * 1000.0)
        if bits & GPS_VEL:
            vn, ve, vd = g[GPS_VEL_NED]
            self._zvu[0:3] = ve, vn, -vd
            self._zvu[3:6] = p["EKF2_GPS_V_NOISE"] ** 2
            self._zvu[6:9] = 1.0
            self._vector(t_meas, k.E_V, p["EKF2_GPS_V_GATE"])
            self.ratios[R_VEL] = self._vec_ratios.max()
            self._fused["vel"] = t_us
        if bits & (GPS_HPOS | GPS_ALT):
            self._zvu[0:3] = self.origin.to_local(g[GPS_LAT], g[GPS_LON], g[R_ALT])
            noise = p["EKF2_GPS_P_NOISE"]
            self._zvu[3:5] = max(noise, g[GPS_EPH]) ** 2
            self._zvu[5] = max(1.5 * noise, g[GPS_EPV]) ** 2  # PX4's vertical floor
            self._zvu[6:8] = bool(bits & GPS_HPOS)
            self._zvu[8] = bool(bits & GPS_ALT)
            self._vector(t_meas, k.E_P, p["EKF2_GPS_P_GATE"])
            r = self._vec_ratios
            if bits & GPS_HPOS:
                self.ratios[R_POS_H] = max(r[0], r[1])
                self.gps_rejected = self.ratios[R_POS_H] > 1.0
                if not self.gps_rejected:
                    self._fused["pos_h"] = self._fused["pos_h_abs"] = t_us
            if bits & GPS_ALT:
                self.ratios[R_POS_V] = r[2]
                self._fused["pos_v"] = t_us

    def _fuse_baro(self, t_us: int, b: np.ndarray) -> None:
        p = self.params
        if not int(p["EKF2_BARO_CTRL"]):
            return
        h = baro_height(float(b[BARO_PRESSURE]))
        if self._baro_offset is None:  # the first sample sets the datum at the filter's height
            self._baro_offset = h - float(self.x[k.X_P + 2])
        self._zvu[2] = h - self._baro_offset
        self._zvu[5] = p["EKF2_BARO_NOISE"] ** 2
        self._zvu[6:9] = 0.0
        self._zvu[8] = True
        self._vector(t_us - round(p["EKF2_BARO_DELAY"] * 1000.0), k.E_P,
                     p["EKF2_BARO_GATE"])
        self.ratios[R_POS_V] = self._vec_ratios[2]
        self._fused["pos_v"] = t_us

    def _fuse_mag(self, t_us: int, m: np.ndarray) -> None:
        p = self.params
        if int(p["EKF2_MAG_TYPE"]) == MAG_NONE:
            return
        yaw = k.mag_yaw(m, self.x, self._declination())
        self._yaw(t_us, yaw, p["EKF2_HEAD_NOISE"], p["EKF2_HDG_GATE"])

    def _fuse_vision(self, t_us: int, v: np.ndarray) -> None:
        p = self.params
        bits = int(p["EKF2_EV_CTRL"])
        t_meas = t_us - round(p["EKF2_EV_DELAY"] * 1000.0)
        if bits & (EV_HPOS | EV_VPOS):
            self._zvu[0:3] = v[VISION_POS]
            self._zvu[3:6] = p["EKF2_EVP_NOISE"] ** 2
            self._zvu[6:8] = bool(bits & EV_HPOS)
            self._zvu[8] = bool(bits & EV_VPOS)
            self._vector(t_meas, k.E_P, p["EKF2_EVP_GATE"])
            if bits & EV_HPOS:
                self.ratios[R_POS_H] = max(self._vec_ratios[0], self._vec_ratios[1])
                self._fused["pos_h"] = t_us
            if bits & EV_VPOS:
                self.ratios[R_POS_V] = self._vec_ratios[2]
                self._fused["pos_v"] = t_us
        if bits & EV_YAW:
            self._yaw(t_meas, float(v[VISION_EULER][2]), p["EKF2_EVA_NOISE"],
                      p["EKF2_HDG_GATE"])

    def _yaw(self, t_meas: int, yaw: float, noise: float, gate: float) -> None:
        self.ratios[R_MAG] = k.fuse_yaw_block(self.block, t_meas, yaw, noise * noise, gate)
        self._fused["yaw"] = t_meas

    # -- status -----------------------------------------------------------------------------

    def _aiding(self, source: str) -> bool:
        t = self._fused[source]
        return t >= 0 and self._t_us - t <= AIDING_TIMEOUT_US

    @property
    def flags(self) -> int:
        """ESTIMATOR_STATUS_FLAGS of the present solution."""
        if not self.initialised:
            return 0
        f = FLAG_ATTITUDE if self.tilt_aligned else 0
        if self._aiding("vel") or self._aiding("pos_h"):
            f |= FLAG_VEL_HORIZ
        if self._aiding("vel") or self._aiding("pos_v"):
            f |= FLAG_VEL_VERT
        if self._aiding("pos_h"):
            f |= FLAG_POS_HORIZ_REL
        if self._aiding("pos_h_abs"):
            f |= FLAG_POS_HORIZ_ABS
        if self._aiding("pos_v"):
            f |= FLAG_POS_VERT_ABS
        if not (self._aiding("pos_h") or self._aiding("vel")):
            f |= FLAG_CONST_POS_MODE
        if self.gps_rejected:
            f |= FLAG_GPS_GLITCH
        return f

    @property
    def tilt_aligned(self) -> bool:
        P = self.P
        return bool(P[k.E_TH, k.E_TH] + P[k.E_TH + 1, k.E_TH + 1] < TILT_ALIGN_VAR)

    def variances(self) -> np.ndarray:
        """The covariance diagonal (error-state order E_*)."""
        return np.diag(self.P).copy()

    def accuracy(self) -> tuple[float, float]:
        """(horizontal, vertical) position standard deviation [m]."""
        P = self.P
        return math.sqrt(P[0, 0] + P[1, 1]), math.sqrt(P[2, 2])

    def prearm_problem(self) -> str | None:
        """PX4's estimator pre-arm check: None when the solution is good to arm on."""
        if not self.initialised:
            return "waiting for estimator to initialize"
        if not self.tilt_aligned or math.sqrt(self.P[k.E_TH + 2, k.E_TH + 2]) > YAW_ALIGN_SD:
            return "ekf not converged"
        if not (self._aiding("pos_h") and self._aiding("pos_v")):
            return "ekf not converged (no position aiding)"
        p, r = self.params, self.ratios
        for i, what, limit in ((R_POS_H, "horizontal position", "COM_ARM_EKF_POS"),
                               (R_VEL, "velocity", "COM_ARM_EKF_VEL"),
                               (R_POS_V, "height", "COM_ARM_EKF_HGT"),
                               (R_MAG, "heading", "COM_ARM_EKF_YAW")):
            if r[i] > p[limit]:
                return f"ekf high {what} innovation (test ratio {r[i]:.2f} > {p[limit]:g})"
        return None


def lowpass_alpha(cutoff_hz: float, dt: float) -> float:
    """Gain of a first-order low-pass of ``cutoff_hz`` sampled every ``dt`` seconds."""
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt / (rc + dt)
