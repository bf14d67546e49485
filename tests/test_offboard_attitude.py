"""SET_ATTITUDE_TARGET as PX4 reads it: the attitude quaternion with the thrust unless
ATTITUDE_IGNORE, else all three body rates with the thrust; flown by the paper's inner loop
(the kernel controllers), refused with a reason by a controller that has no attitude input,
and refused when a used field is not a number."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _mav_harness import Harness
from pymavlink.dialects.v20 import development as M

from autopilot import frames
from autopilot.wire import PX4_MAIN_OFFBOARD

RATES_IGNORED = 7  # roll, pitch and yaw rate ignored: attitude + thrust (MAVSDK set_attitude)
ATTITUDE_IGNORED = M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # rates + thrust


def _q_ned(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple:
    return frames.quat_from_rot(frames.rot_zyx(*(math.radians(a) for a in
                                                 (roll_deg, pitch_deg, yaw_deg))))


def _att(h: Harness, roll: float, pitch: float, yaw: float, thrust: float, mask=RATES_IGNORED):
    return M.MAVLink_set_attitude_target_message(0, h.sysid, 1, mask, _q_ned(roll, pitch, yaw),
                                                 0, 0, 0, thrust)


def _rates(h: Harness, p: float, q: float, r: float, thrust: float, mask=ATTITUDE_IGNORED):
    return M.MAVLink_set_attitude_target_message(0, h.sysid, 1, mask, [0, 0, 0, 0],
                                                 *(math.radians(v) for v in (p, q, r)), thrust)


def _stream(h: Harness, seconds: float, msg, period: float = 0.05) -> None:
    for _ in range(round(seconds / period)):
        h.send(msg)
        h.run(period)


def _euler_ned_deg(h: Harness) -> np.ndarray:
    return np.degrees(frames.euler_enu_to_ned(*h.plant.state[6:9]))


def _airborne_in_offboard(h: Harness) -> None:
    h.take_off(8.0)
    _stream(h, 0.2, _att(h, 0, 0, 0, 0.362))
    assert h.set_mode(PX4_MAIN_OFFBOARD).result == M.MAV_RESULT_ACCEPTED


def test_attitude_setpoints_are_flown_by_the_paper_inner_loop() -> None:
    h = Harness(profile="api")
    _airborne_in_offboard(h)
    _stream(h, 1.0, _att(h, 20, -10, 45, 0.40))
    roll, pitch, _ = _euler_ned_deg(h)
    assert (roll, pitch) == pytest.approx((20, -10), abs=2.0)  # while it still turns
    _stream(h, 3.0, _att(h, 20, -10, 45, 0.40))  # the yaw loop is the slow one (kappa 1/s)
    assert _euler_ned_deg(h) == pytest.approx((20, -10, 45), abs=1.0)
    assert h.autopilot.last.ref[15] == pytest.approx(0.40)  # the thrust, as given
    _stream(h, 1.0, _att(h, 50, 0, 45, 0.42))  # beyond the tilt limit: held at it
    assert _euler_ned_deg(h)[0] == pytest.approx(h.autopilot.params["CTL_TILT_MAX"], abs=1.0)
    z = h.plant.state[2]
    _stream(h, 1.0, _att(h, 0, 0, 45, 0.30))  # less thrust than hover: it sinks
    assert h.plant.state[5] < -0.5 and h.plant.state[2] < z
    assert h.commander.mode_name == "Offboard"


def test_body_rate_setpoints_turn_the_attitude_at_the_given_rates() -> None:
    h = Harness(profile="api")
    _airborne_in_offboard(h)
    _stream(h, 1.0, _att(h, 0, 0, 90, 0.362))  # level, heading east as it took off
    yaw0 = _euler_ned_deg(h)[2]
    _stream(h, 2.0, _rates(h, 0, 0, 30, 0.362))
    assert (_euler_ned_deg(h)[2] - yaw0) == pytest.approx(60.0, abs=4.0)
    _stream(h, 0.5, _rates(h, 20, 0, 0, 0.362))
    assert _euler_ned_deg(h)[0] == pytest.approx(10.0, abs=2.5)
    _stream(h, 0.5, _rates(h, 0, 0, 0, 0.362))  # zero rates hold the attitude reached
    assert _euler_ned_deg(h)[0] == pytest.approx(10.0, abs=2.5)


def test_offboard_from_the_ground_lifts_off_only_above_hover_thrust() -> None:
    h = Harness(profile="api")
    hover, _ = h.commander.attitude_envelope()
    assert hover == pytest.approx(0.36, abs=0.005)  # m g / (4 b omega_max^2)
    h.run(0.1)
    assert h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    _stream(h, 0.2, _att(h, 0, 0, 0, 0.0))
    assert h.set_mode(PX4_MAIN_OFFBOARD).result == M.MAV_RESULT_ACCEPTED
    _stream(h, 1.0, _att(h, 0, 0, 0, 0.2))
    assert h.plant.state[2] == 0.0 and h.commander.landed
    _stream(h, 1.5, _att(h, 0, 0, 0, 0.45))
    assert h.plant.state[2] > 0.5 and not h.commander.landed


def test_leaving_attitude_setpoints_brakes_from_where_the_vehicle_is() -> None:
    h = Harness(profile="api")
    _airborne_in_offboard(h)
    _stream(h, 1.5, _att(h, 0, 15, 0, 0.38))  # nose down (NED pitch -15 is forward): moves
    assert np.linalg.norm(h.plant.state[3:5]) > 1.0
    h.set_mode(4, 3)  # Hold (AUTO_LOITER)
    h.run(4.0)
    assert np.linalg.norm(h.plant.state[3:6]) < 0.2
    assert h.autopilot.last.ref[12] == 0.0  # the position reference again


@pytest.mark.parametrize(
    ("make", "reason"),
    [
        (lambda h: _att(h, 0, 0, 0, 1.5), "thrust not in 0..1"),
        (lambda h: _att(h, 0, 0, 0, math.nan), "thrust not in 0..1"),
        (lambda h: M.MAVLink_set_attitude_target_message(0, h.sysid, 1, RATES_IGNORED,
                                                        [0, 0, 0, 0], 0, 0, 0, 0.4),
         "quaternion"),
        (lambda h: _rates(h, 0, 0, 10, 0.4, mask=ATTITUDE_IGNORED | 4), "rates incomplete"),
        (lambda h: M.MAVLink_set_attitude_target_message(0, h.sysid, 1, ATTITUDE_IGNORED,
                                                        [0, 0, 0, 0], math.inf, 0, 0, 0.4),
         "rates not finite"),
        (lambda h: _att(h, 0, 0, 0, 0.4, mask=RATES_IGNORED
                        | M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE), "without thrust"),
    ],
)
def test_bad_attitude_setpoints_are_refused_with_a_reason(make, reason: str) -> None:
    h = Harness(profile="api")
    h.run(0.1)
    h.new()
    h.send(make(h))
    h.run(0.05)
    assert reason in "".join(h.texts()), h.texts()  # STATUSTEXT comes in 50-character chunks
    assert h.commander.attitude_target is None
    assert h.set_mode(PX4_MAIN_OFFBOARD).result == M.MAV_RESULT_TEMPORARILY_REJECTED


def test_a_controller_without_an_attitude_input_refuses_attitude_setpoints() -> None:
    h = Harness(profile="api")
    h.autopilot.select_controller("pid")
    h.run(0.1)
    h.send(_att(h, 0, 0, 0, 0.4))
    h.run(0.05)
    assert "controller pid does not fly attitude setpoints" in "".join(h.texts())
    assert h.set_mode(PX4_MAIN_OFFBOARD).result == M.MAV_RESULT_TEMPORARILY_REJECTED
