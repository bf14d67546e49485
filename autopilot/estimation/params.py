"""The estimator's on-board parameters: PX4's EKF2_* names and defaults where the meaning is
the same (``src/modules/ekf2/module.yaml`` and ``params_*.yaml``, PX4 v1.14-v1.16), PX4's
commander arming ratios (COM_ARM_EKF_*) and IMU_GYRO_CUTOFF, and the arm-rate filter.
"""

from __future__ import annotations

from autopilot.params import ParamSpec

#: Bits of EKF2_GPS_CTRL (PX4): horizontal position, altitude, 3D velocity.
GPS_HPOS, GPS_ALT, GPS_VEL = 1, 2, 4
#: Bits of EKF2_EV_CTRL (PX4): horizontal position, vertical position, (velocity: unused, the
#: motion capture reading has none), yaw.
EV_HPOS, EV_VPOS, EV_YAW = 1, 2, 8
#: EKF2_MAG_TYPE value that turns magnetometer fusion off (PX4's "None").
MAG_NONE = 5
#: Bit of EKF2_DECL_TYPE (PX4): the declination from the geo look-up at the GNSS position.
DECL_GEO = 1

EKF_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("EKF2_PREDICT_US", 10000.0, 1000.0, 50000.0, "us",
              "period of the covariance prediction (the nominal state follows every IMU sample)",
              integer=True),
    ParamSpec("EKF2_GYR_NOISE", 0.015, 0.0001, 0.1, "rad/s", "rate gyro noise"),
    ParamSpec("EKF2_ACC_NOISE", 0.35, 0.01, 1.0, "m/s^2", "accelerometer noise"),
    ParamSpec("EKF2_GYR_B_NOISE", 0.001, 0.0, 0.01, "rad/s^2", "gyro bias random walk"),
    ParamSpec("EKF2_ACC_B_NOISE", 0.003, 0.0, 0.01, "m/s^3", "accelerometer bias random walk"),
    ParamSpec("EKF2_GBIAS_INIT", 0.1, 0.0, 0.2, "rad/s", "initial gyro bias uncertainty"),
    ParamSpec("EKF2_ABIAS_INIT", 0.2, 0.0, 0.5, "m/s^2", "initial accel bias uncertainty"),
    ParamSpec("EKF2_GPS_CTRL", 7.0, 0.0, 7.0, "",
              "GNSS fusion bits: 1 horizontal position, 2 altitude, 4 velocity", integer=True),
    ParamSpec("EKF2_GPS_P_NOISE", 0.5, 0.01, 10.0, "m", "GNSS position noise (at least)"),
    ParamSpec("EKF2_GPS_V_NOISE", 0.3, 0.01, 5.0, "m/s", "GNSS velocity noise (at least)"),
    ParamSpec("EKF2_GPS_P_GATE", 5.0, 1.0, 10.0, "SD", "GNSS position innovation gate"),
    ParamSpec("EKF2_GPS_V_GATE", 5.0, 1.0, 10.0, "SD", "GNSS velocity innovation gate"),
    ParamSpec("EKF2_GPS_DELAY", 0.0, 0.0, 250.0, "ms",
              "GNSS delay beyond the reading's time stamp (the readings here carry the time "
              "measured: 0; PX4's 110 ms is for stamps at arrival; at most the 256 ms "
              "state history)"),
    ParamSpec("EKF2_REQ_EPH", 3.0, 2.0, 100.0, "m", "largest GNSS EPH to start or arm on"),
    ParamSpec("EKF2_REQ_NSATS", 6.0, 4.0, 12.0, "", "fewest satellites to start or arm on",
              integer=True),
    ParamSpec("EKF2_BARO_CTRL", 1.0, 0.0, 1.0, "", "barometer height fusion (0 off, 1 on)",
              integer=True),
    ParamSpec("EKF2_BARO_NOISE", 3.5, 0.01, 15.0, "m", "barometer height noise"),
    ParamSpec("EKF2_BARO_GATE", 5.0, 1.0, 10.0, "SD", "barometer innovation gate"),
    ParamSpec("EKF2_BARO_DELAY", 0.0, 0.0, 250.0, "ms",
              "barometer delay beyond the reading's time stamp"),
    ParamSpec("EKF2_MAG_TYPE", 0.0, 0.0, 5.0, "",
              "magnetometer fusion: 5 none, any other value heading (PX4's 0 automatic and "
              "1 heading; 3D field fusion is not implemented)", integer=True),
    ParamSpec("EKF2_HEAD_NOISE", 0.3, 0.01, 1.0, "rad", "magnetic heading noise"),
    ParamSpec("EKF2_HDG_GATE", 2.6, 1.0, 10.0, "SD", "heading innovation gate"),
    ParamSpec("EKF2_MAG_DECL", 3.5, -180.0, 180.0, "deg",
              "magnetic declination used without the look-up (EKF2_DECL_TYPE bit 0 off, or "
              "no GNSS fix yet): WMM2025 at the default home, 2026.0"),
    ParamSpec("EKF2_DECL_TYPE", 1.0, 0.0, 7.0, "",
              "declination bits: 1 from the World Magnetic Model at the first GNSS fix, as "
              "PX4's geo look-up (PX4's 2 and 4, saving and fusing it, have no effect)",
              integer=True),
    ParamSpec("EKF2_EV_CTRL", 0.0, 0.0, 15.0, "",
              "vision / motion capture fusion bits: 1 horizontal position, 2 vertical position, "
              "8 yaw (4, velocity, has no effect)", integer=True),
    ParamSpec("EKF2_EVP_NOISE", 0.1, 0.001, 1.0, "m", "vision position noise (at least)"),
    ParamSpec("EKF2_EVA_NOISE", 0.1, 0.001, 1.0, "rad", "vision yaw noise (at least)"),
    ParamSpec("EKF2_EVP_GATE", 5.0, 1.0, 10.0, "SD", "vision position innovation gate"),
    ParamSpec("EKF2_EV_DELAY", 0.0, 0.0, 250.0, "ms",
              "vision delay beyond the reading's time stamp"),
    ParamSpec("COM_ARM_EKF_POS", 0.5, 0.1, 1.0, "",
              "largest position innovation test ratio to arm on"),
    ParamSpec("COM_ARM_EKF_VEL", 0.5, 0.1, 1.0, "",
              "largest velocity innovation test ratio to arm on"),
    ParamSpec("COM_ARM_EKF_HGT", 1.0, 0.1, 1.0, "",
              "largest height innovation test ratio to arm on"),
    ParamSpec("COM_ARM_EKF_YAW", 0.5, 0.1, 1.0, "",
              "largest heading innovation test ratio to arm on"),
    ParamSpec("IMU_GYRO_CUTOFF", 40.0, 0.0, 500.0, "Hz",
              "low-pass of the body rates the controllers fly on (first order; 0: off)"),
    ParamSpec("ARM_RATE_CUTOFF", 30.0, 1.0, 500.0, "Hz",
              "low-pass of the arm rates differentiated from the potentiometers"),
)
