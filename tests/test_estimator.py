"""The on-board EKF (autopilot.estimation) against a known truth: RMS errors and consistency at
rest, on a moving trajectory and in the offline square; the GNSS delay compensation; arming
refused over MAVLink until it has converged. The readings are synthesised from the truth
(tests/_ekf_truth.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _ekf_truth import ACCEL_BIAS, GYRO_BIAS, PlantSensors, TrajectorySensors
from _mav_harness import Harness, mavlink

from autopilot.estimation import EKF_SPECS, Ekf
from autopilot.estimation import kernel as k
from autopilot.io import SensorInput
from autopilot.params import ParamTable
from autopilot.vehicle import Autopilot
from gcs_scripts.flights.estimator import attitude_error

SETTLE_US = 10_000_000  #: errors are taken after this [us]


def fly(moving: bool, seconds: float, params: dict[str, float] | None = None,
        seed: int = 0, arrival_stamps: bool = False) -> dict[str, np.ndarray]:
    """Run the EKF on synthesised readings; RMS errors, mean NEES per dimension of position,
    velocity and attitude, the accepted share of GNSS position fusions, the final biases."""
    inputs = SensorInput()
    world = TrajectorySensors(inputs, moving, seed, arrival_stamps)
    table = ParamTable(EKF_SPECS)
    table.update(params or {})
    ekf = Ekf(table, 9.81)
    omega = np.zeros(4)
    errors, nees, ratios = [], [], []
    gps_t = -1
    for i in range(round(seconds * 1000)):
        t = i * 1000
        world.sample(t)
        ekf.update(t, inputs, omega)
        if t < SETTLE_US:
            continue
        p, v, e = world.truth(t)
        o = ekf.out
        err = np.concatenate([o[0:3] - p, o[3:6] - v, attitude_error(o[6:9], e)])
        errors.append(err)
        err[6:9] = -err[6:9]  # the filter's error is estimate minus truth in its own sign
        cov = ekf.P[:9, :9]
        nees.append([err[b] @ np.linalg.solve(cov[b, b], err[b]) / 3.0
                     for b in (slice(0, 3), slice(3, 6), slice(6, 9))])
        if inputs.gps.t_us != gps_t:
            gps_t = inputs.gps.t_us
            ratios.append(ekf.ratios[1])
    e = np.array(errors)
    rms = np.sqrt((e ** 2).mean(axis=0))
    return {"rms": rms, "nees": np.mean(nees, axis=0),
            "accepted": np.mean(np.array(ratios) <= 1.0), "x": ekf.x.copy()}


def report(name: str, r: dict[str, np.ndarray]) -> None:
    rms = r["rms"]
    print(f"{name}: RMS position {np.round(rms[0:3], 3)} m, velocity {np.round(rms[3:6], 3)} m/s, "
          f"attitude {np.round(np.degrees(rms[6:9]), 3)} deg; NEES/dim pos, vel, att "
          f"{np.round(r['nees'], 2)}; GNSS accepted {r['accepted']:.1%}")


@pytest.mark.slow
def test_at_rest_errors_and_consistency() -> None:
    r = fly(False, 40.0)
    report("rest", r)
    rms = r["rms"]
    assert np.all(rms[0:3] < 0.3) and np.all(rms[3:6] < 0.1)
    # at rest a horizontal accelerometer bias and a tilt are one thing: 0.1 m/s^2 is 0.6 deg
    assert np.all(np.degrees(rms[6:8]) < 1.0) and math.degrees(rms[8]) < 3.0
    assert np.allclose(r["x"][k.X_BG:k.X_BA], GYRO_BIAS, atol=2e-3)
    # not overconfident: the errors are within what the covariance claims
    assert np.all(r["nees"] < 3.0) and np.all(r["nees"] > 0.0)
    assert r["accepted"] > 0.99


@pytest.mark.slow
def test_moving_errors_biases_and_consistency() -> None:
    r = fly(True, 60.0)
    report("circle", r)
    rms = r["rms"]
    assert np.all(rms[0:3] < 0.3) and np.all(rms[3:6] < 0.1)
    assert np.all(np.degrees(rms[6:9]) < 1.0)
    # moving makes the horizontal accelerometer bias observable
    assert np.allclose(r["x"][k.X_BA:k.X_LEN], ACCEL_BIAS, atol=0.03)
    assert np.all(r["nees"] < 3.0)
    assert r["accepted"] > 0.99


@pytest.mark.slow
def test_gnss_delay_compensation_matters() -> None:
    """GNSS readings 110 ms old, stamped at arrival: fused as if they were new they are
    1.2 m/s x 0.11 s = 0.13 m behind on the circle; with EKF2_GPS_DELAY they are fused
    against the state of their time, as well as readings stamped with the time measured."""
    stamped = fly(True, 30.0)["rms"]
    right = fly(True, 30.0, {"EKF2_GPS_DELAY": 110.0}, arrival_stamps=True)["rms"]
    wrong = fly(True, 30.0, arrival_stamps=True)["rms"]
    print("horizontal position RMS with the delay", np.round(right[0:2], 3), "without",
          np.round(wrong[0:2], 3))
    assert np.linalg.norm(wrong[0:2]) > 1.5 * np.linalg.norm(right[0:2])
    assert np.allclose(right, stamped, rtol=0.05, atol=0.0)


def test_exact_state_passthrough_is_the_default() -> None:
    ap = Autopilot()
    assert ap.ekf is None and ap.state is ap.sensors.state.values
    with pytest.raises(ValueError, match="estimator 'kalman' unknown"):
        Autopilot(estimator="kalman")


def test_refused_parameter_keeps_the_old_value() -> None:
    table = ParamTable(EKF_SPECS)
    ekf = Ekf(table, 9.81)
    assert table.set("EKF2_GYR_NOISE", -1.0) is not None
    assert table.set("EKF2_PREDICT_US", 2500.5) is not None
    assert ekf.noise[k.N_GYR] == 0.015 and ekf.noise[k.N_PREDICT_S] == 0.01
    assert table.set("EKF2_GYR_NOISE", 0.02) is None and ekf.noise[k.N_GYR] == 0.02


def _arm(h: Harness):
    return h.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)


@pytest.mark.parametrize("seed", [0, 4])  # 4: the GNSS height at the start 0.3 m off
def test_arming_refused_until_the_estimator_has_converged(seed: int) -> None:
    """Refused before convergence, accepted after; the ground is the one of the first
    solution (taken from the zeros before it, a start 0.3 m off read as not landed)."""
    h = Harness(estimator="ekf",
                sensors=lambda plant, inputs: PlantSensors(plant, inputs, seed=seed))
    try:
        h.run(0.01)
        ack = _arm(h)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert "Arming denied: waiting for estimator to initialize" in h.texts()
        h.run(5.0)
        assert h.autopilot.ekf.prearm_problem() is None
        ack = _arm(h)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, h.texts()
    finally:
        h.close()


def test_arming_refused_without_enough_satellites() -> None:
    h = Harness(estimator="ekf",
                sensors=lambda plant, inputs: PlantSensors(plant, inputs, sats=4))
    try:
        h.run(5.0)
        ack = _arm(h)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert h.texts()[-1] == "Arming denied: waiting for estimator to initialize"
        assert not h.autopilot.armed
    finally:
        h.close()


@pytest.mark.slow
def test_square_flown_on_the_estimate() -> None:
    """The offline square flown by st on the EKF (readings of the plant's state)."""
    from autopilot.frames import wrap_pi
    from sitl.build import scenario_vehicle
    from sitl.offline import FoldSchedule
    from sitl.scenarios import SQUARE

    v = scenario_vehicle(SQUARE, "st", estimator="ekf")
    v.loop.sensors = PlantSensors(v.plant, v.autopilot.sensors)
    v.loop.sensors.sample(0)
    v.loop.attachments.append(FoldSchedule(SQUARE, v.autopilot))
    errors = []
    while v.loop.t_us < round(SQUARE.duration_s * 1e6) and not v.plant.crashed:
        v.loop.tick()
        s, o = v.plant.state, v.autopilot.state
        if v.loop.t_us > 1_000_000:
            errors.append(np.r_[o[0:6] - s[0:6], [wrap_pi(o[6 + j] - s[6 + j]) for j in range(3)]])
    assert not v.plant.crashed, v.plant.crash_reason
    rms = np.sqrt((np.array(errors) ** 2).mean(axis=0))
    print("square on the EKF: RMS position", np.round(rms[0:3], 3), "velocity",
          np.round(rms[3:6], 3), "attitude deg", np.round(np.degrees(rms[6:9]), 3))
    assert np.all(rms[0:3] < 0.3) and np.all(rms[3:6] < 0.15) and np.all(np.degrees(rms[6:9]) < 2)


def test_estimator_status_and_attitude_come_from_the_estimate() -> None:
    h = Harness(estimator="ekf", sensors=PlantSensors)
    try:
        h.run(5.0)
        h.new()
        status = h.wait_for("ESTIMATOR_STATUS", timeout=3.0)
        assert status is not None
        want = (mavlink.ESTIMATOR_ATTITUDE | mavlink.ESTIMATOR_VELOCITY_HORIZ
                | mavlink.ESTIMATOR_POS_HORIZ_ABS | mavlink.ESTIMATOR_POS_VERT_ABS)
        assert status.flags & want == want
        assert not status.flags & mavlink.ESTIMATOR_CONST_POS_MODE
        assert 0.0 < status.pos_horiz_accuracy < 1.0 and 0.0 < status.pos_vert_accuracy < 1.0
        assert max(status.vel_ratio, status.pos_horiz_ratio, status.pos_vert_ratio,
                   status.mag_ratio) < 1.0
        att = h.wait_for("ATTITUDE", timeout=1.0)
        est, truth = h.autopilot.state, h.plant.state
        # NED/FRD roll is the FLU roll; the message holds the estimate of its tick, not the truth
        assert abs(att.roll - est[6]) < 1e-3
        assert abs(est[6] - truth[6]) > 1e-5
    finally:
        h.close()


def test_arm_angles_and_their_filtered_rates_come_from_the_potentiometers() -> None:
    inputs = SensorInput()
    ekf = Ekf(ParamTable(EKF_SPECS), 9.81)
    rates = np.array([1.0, -0.5, 0.0, 2.0])
    for i in range(500):  # 0.5 s of a ramp, one reading a tick
        inputs.arms.write(i * 1000, 0.1 + rates * i * 1e-3)
        ekf.update(i * 1000, inputs, np.arange(4.0))
    assert np.allclose(ekf.out[16:20], 0.1 + rates * 0.499)
    assert np.allclose(ekf.out[20:24], rates, rtol=1e-6, atol=1e-9)
    assert np.array_equal(ekf.out[12:16], np.arange(4.0))  # the last commanded rotor speeds


def _tilt_share_of_heading(est: np.ndarray, truth: np.ndarray, field_enu: np.ndarray) -> float:
    """The heading error [rad] that a tilt error makes: the magnetic heading is taken with the
    estimated tilt, so a tilt error dw (world frame, estimate to truth) about the horizontal
    field's axis turns the measured heading by B_z (B_h . dw_h) / |B_h|^2 (tan(inclination)
    times that tilt), and the filter's yaw follows it."""
    from autopilot.frames import rot_zyx

    d = rot_zyx(*truth) @ rot_zyx(*est).T
    dw = 0.5 * np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])
    b = field_enu
    return float(-b[2] * (b[0] * dw[0] + b[1] * dw[1]) / (b[0] ** 2 + b[1] ** 2))


@pytest.mark.parametrize("seed", [0, 9])  # 9: the largest heading error of seeds 0-9
def test_the_declination_is_looked_up_at_the_gnss_position(seed: int) -> None:
    """Far from the default home (Anchorage, WMM2025 declination 14.2 deg east) the heading
    is right with PX4's geo look-up (EKF2_DECL_TYPE bit 0), but for the tilt error's share,
    and off by the error of EKF2_MAG_DECL without it."""
    from dataclasses import replace

    from autopilot.frames import NED_TO_ENU, wrap_pi
    from autopilot.geomag import ONBOARD_YEAR, declination, wmm_field_ned
    from sitl.build import mavlink_vehicle
    from sitl.config import load_config

    home = (61.2181, -149.9003, 40.0)
    field = NED_TO_ENU @ wmm_field_ned(*home, ONBOARD_YEAR)
    errors, left = {}, {}
    for bits in (1, 0):
        v = mavlink_vehicle(replace(load_config(None, "realistic"), seed=seed), home=home)
        assert v.autopilot.params.set("EKF2_DECL_TYPE", bits) is None
        v.loop.run_until(4_000_000)
        assert v.autopilot.ekf.initialised
        est, truth = v.autopilot.state[6:9], v.plant.state[6:9]
        errors[bits] = math.degrees(wrap_pi(est[2] - truth[2]))
        left[bits] = errors[bits] - math.degrees(_tilt_share_of_heading(est, truth, field))
    want = math.degrees(declination(*home))
    print("yaw error with the look-up", round(errors[1], 2), "without", round(errors[0], 2),
          "declination", round(want, 2), "less the tilt's share", round(left[1], 2))
    assert want > 10.0
    # the tilt error (the accelerometer's turn-on bias / g, sigma 1.2 deg) times tan 77 deg =
    # 4.3 is most of the heading error (seeds 0-9: -3.3 to 8.6 deg); what is left is the
    # heading fusion's own (seeds 0-9: within 1.5 deg, SD 0.9): 3 deg
    assert abs(left[1]) < 3.0
    # the same world and draws: the two differ by the error of the default EKF2_MAG_DECL, 3.5
    assert errors[0] - errors[1] == pytest.approx(want - 3.5, abs=0.5)


@pytest.mark.slow  # a vehicle process at real time: about 5 s of simulated time
def test_over_mavlink_the_realistic_sitl_refuses_arming_until_converged() -> None:
    """``morphquad sitl --world realistic --gains robust`` (the process, UDP): an arm sent at
    the first heartbeat, before the EKF has converged (about 3 s after the start), is refused
    with PX4's reason in a STATUSTEXT; once ESTIMATOR_STATUS says the solution is good it is
    accepted. Real time, so that the first command lands well before convergence."""
    import time

    from _sitl_process import sitl
    from pymavlink import mavutil

    refusals = ("Arming denied: waiting for estimator to initialize",
                "Arming denied: ekf not converged")
    with sitl("--world", "realistic", "--gains", "robust", speed="1") as s:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{s.gcs}", source_system=255,
                                          source_component=190, dialect="common")
        try:
            assert conn.wait_heartbeat(timeout=60.0) is not None

            def arm():  # noqa: ANN202 (the COMMAND_ACK and the STATUSTEXTs before it)
                conn.mav.command_long_send(s.sysid, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                           0, 1, 0, 0, 0, 0, 0, 0)
                texts, end = [], time.monotonic() + 10.0
                while time.monotonic() < end:
                    m = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True,
                                        timeout=0.5)
                    if m is not None and m.get_type() == "STATUSTEXT":
                        texts.append(m.text)
                    elif m is not None and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                        late = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5)
                        return m, texts + ([late.text] if late is not None else [])
                raise AssertionError("no COMMAND_ACK to the arm command")

            ack, texts = arm()
            assert ack.result in (mavlink.MAV_RESULT_DENIED,
                                  mavlink.MAV_RESULT_TEMPORARILY_REJECTED), ack
            assert any(t in refusals for t in texts), texts
            want = mavlink.ESTIMATOR_ATTITUDE | mavlink.ESTIMATOR_POS_HORIZ_ABS
            status = conn.recv_match(type="ESTIMATOR_STATUS", blocking=True, timeout=30.0,
                                     condition=f"ESTIMATOR_STATUS.flags & {want} == {want}")
            assert status is not None, "the estimator never reported a position solution"
            for _ in range(20):  # then the pre-arm check passes within a few seconds
                ack, texts = arm()
                if ack.result == mavlink.MAV_RESULT_ACCEPTED:
                    break
                time.sleep(0.5)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED, texts
        finally:
            conn.close()
