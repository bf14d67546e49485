"""The flight modes flown on the real plant through the MAVLink vehicle, in process: takeoff,
landing and auto-disarm, Return, Offboard (setpoint types, loss), link-loss failsafe, mission
with the fold item, orbit, Position sticks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _mav_harness import NAN, Harness
from pymavlink.dialects.v20 import development as mavlink

from autopilot import frames
from autopilot.wire import (
    MAV_CMD_FOLD,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
)

M = mavlink
ACCEPTED = M.MAV_RESULT_ACCEPTED
POS_MASK = 2552  # MAVSDK position NED + yaw


def _landed_states(h: Harness) -> list[int]:
    seen = []
    for m in h.received:
        if m.get_type() == "EXTENDED_SYS_STATE" and (not seen or seen[-1] != m.landed_state):
            seen.append(m.landed_state)
    return seen


@pytest.mark.slow
def test_takeoff_land_auto_disarm_and_landed_states() -> None:
    h = Harness(profile="api")
    h.take_off(3.0)
    assert h.pos[2] == pytest.approx(3.0, abs=0.15)
    ack = h.ack(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)
    assert ack.result == ACCEPTED and h.commander.mode_name == "Land"
    for _ in range(200):
        h.run(0.1)
        if not h.commander.armed:
            break
    assert not h.commander.armed
    assert h.pos[2] < 0.05
    texts = h.texts()
    assert any("Landing detected" in t for t in texts)
    assert any("auto-disarm" in t for t in texts)
    states = _landed_states(h)
    assert states[:1] == [M.MAV_LANDED_STATE_ON_GROUND]
    for s in (M.MAV_LANDED_STATE_TAKEOFF, M.MAV_LANDED_STATE_IN_AIR,
              M.MAV_LANDED_STATE_LANDING):
        assert s in states
    assert states[-1] == M.MAV_LANDED_STATE_ON_GROUND
    # the mode is Hold again after the disarm, so that arming works at once
    assert h.commander.mode_name == "Hold"


def test_armed_without_takeoff_disarms_after_the_preflight_timeout() -> None:
    h = Harness(nav={"COM_DISARM_PRFLT": 2.0})
    h.run(0.2)
    assert h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    h.run(1.5)
    assert h.commander.armed
    h.run(1.0)
    assert not h.commander.armed


def test_return_climbs_flies_home_and_lands() -> None:
    h = Harness(nav={"RTL_RETURN_ALT": 4.0})
    h.take_off(2.0)
    c = h.commander
    lat, lon, alt = c.origin.to_global(5.0, -4.0, 2.0)
    h.ack(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, lon, alt)
    h.run(10.0)
    assert h.pos[0:2] == pytest.approx([5.0, -4.0], abs=0.5)
    assert h.ack(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == ACCEPTED
    top = 0.0
    for _ in range(400):
        h.run(0.1)
        top = max(top, h.pos[2])
        if not c.armed:
            break
    assert top == pytest.approx(4.0, abs=0.3)
    assert not c.armed
    assert h.pos == pytest.approx([0.0, 0.0, 0.0], abs=0.3)


def _stream(h: Harness, seconds: float, make, period: float = 0.05) -> None:
    n = int(round(seconds / period))
    for _ in range(n):
        h.send(make())
        h.run(period)


def _pos_sp(h: Harness, n: float, e: float, d: float, yaw: float = 0.0,
            mask: int = POS_MASK, frame: int = M.MAV_FRAME_LOCAL_NED):
    return lambda: M.MAVLink_set_position_target_local_ned_message(
        int(h.loop.t_us / 1000), h.sysid, 1, frame, mask, n, e, d, 0, 0, 0, 0, 0, 0, yaw, 0)


def test_offboard_square_by_position_setpoints() -> None:
    h = Harness(profile="api")
    h.take_off(2.0)
    flag = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert h.ack(M.MAV_CMD_DO_SET_MODE, flag, PX4_MAIN_OFFBOARD).result == \
        M.MAV_RESULT_TEMPORARILY_REJECTED
    _stream(h, 0.3, _pos_sp(h, 0, 0, -2.0))
    assert h.ack(M.MAV_CMD_DO_SET_MODE, flag, PX4_MAIN_OFFBOARD).result == ACCEPTED
    hb = h.wait_for("HEARTBEAT", timeout=1.5)
    assert hb.custom_mode == 393216  # OFFBOARD, what MAVSDK's watchdog checks
    corners = [(0, 3, -2), (3, 3, -2), (3, 0, -2), (0, 0, -2)]  # north, east, down
    peak_speed = 0.0
    for n, e, d in corners:
        for _ in range(int(8.0 / 0.05)):
            h.send(_pos_sp(h, n, e, d)())
            h.run(0.05)
            peak_speed = max(peak_speed, float(np.linalg.norm(h.plant.state[3:6])))
        enu = frames.ned_to_enu([n, e, d])
        assert h.pos == pytest.approx(enu, abs=0.15), (n, e, d)
    # the move between corners is smooth and bounded by MPC_XY_VEL_MAX
    assert 0.5 < peak_speed <= 1.1 * h.commander.p["MPC_XY_VEL_MAX"]
    target = h.wait_for("POSITION_TARGET_LOCAL_NED", timeout=1.0)
    assert target.z == pytest.approx(-2.0, abs=0.05)


def test_offboard_velocity_and_yaw_rate_setpoints() -> None:
    h = Harness(profile="api")
    h.take_off(2.0)
    ignore_pos_acc_yaw = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
                          | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
                          | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                          | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
                          | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                          | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE)

    def vel():
        return M.MAVLink_set_position_target_local_ned_message(
            0, h.sysid, 1, M.MAV_FRAME_LOCAL_NED, ignore_pos_acc_yaw, 0, 0, 0, 1.0, 0.0, -0.2,
            0, 0, 0, 0, 0.3)

    _stream(h, 0.2, vel)
    h.set_mode(PX4_MAIN_OFFBOARD)
    _stream(h, 4.0, vel)
    v = h.plant.state[3:6]
    assert frames.enu_to_ned(v) == pytest.approx([1.0, 0.0, -0.2], abs=0.1)
    rate_ned = frames.yaw_rate_enu_to_ned(float(h.plant.state[11]))
    assert rate_ned == pytest.approx(0.3, abs=0.05)


_VELOCITY_ONLY = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
                  | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                  | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                  | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                  | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


@pytest.mark.parametrize(("axis", "ned", "bound_m"), [("up", (0.0, 0.0, -1.5), 0.5),
                                                      ("north", (1.5, 0.0, 0.0), 0.45)])
def test_offboard_velocity_zero_stops_within_half_a_metre(axis: str, ned, bound_m: float
                                                          ) -> None:
    """vz = 0 sent while climbing at 1.5 m/s stops as PX4's velocity control does: the velocity
    change takes what the acceleration limit (MPC_ACC_UP_MAX / _HOR_MAX) needs, no more."""
    h = Harness(profile="api")
    h.take_off(2.0)

    def vel(v):
        return lambda: M.MAVLink_set_position_target_local_ned_message(
            0, h.sysid, 1, M.MAV_FRAME_LOCAL_NED, _VELOCITY_ONLY, 0, 0, 0, *v, 0, 0, 0, 0, 0)

    _stream(h, 0.2, vel((0.0, 0.0, 0.0)))
    h.set_mode(PX4_MAIN_OFFBOARD)
    _stream(h, 4.0, vel(ned))
    k = 2 if axis == "up" else 1  # ENU z, or ENU y (north)
    assert h.plant.state[3 + k] == pytest.approx(1.5, abs=0.05)
    at_stop, furthest, stopped_after = float(h.plant.state[k]), float(h.plant.state[k]), None
    for i in range(60):
        _stream(h, 0.05, vel((0.0, 0.0, 0.0)))
        furthest = max(furthest, float(h.plant.state[k]))
        if stopped_after is None and abs(h.plant.state[3 + k]) < 0.05:
            stopped_after = (i + 1) * 0.05
    assert furthest - at_stop <= bound_m
    assert stopped_after is not None and stopped_after <= 1.0
    assert abs(h.plant.state[3 + k]) < 0.05 and abs(h.plant.state[k] - furthest) < 0.1


def test_offboard_body_frame_and_bad_setpoints() -> None:
    h = Harness(profile="api")
    h.take_off(2.0)
    _stream(h, 0.2, _pos_sp(h, 0, 0, -2.0))
    h.set_mode(PX4_MAIN_OFFBOARD)
    before = h.commander.nav.segment.copy()
    # NaN in a used field, an unknown frame: refused with a reason, nothing changes
    h.send(M.MAVLink_set_position_target_local_ned_message(0, h.sysid, 1, 1, POS_MASK, NAN, 0,
                                                           -2, 0, 0, 0, 0, 0, 0, 0, 0))
    h.send(M.MAVLink_set_position_target_local_ned_message(0, h.sysid, 1, 33, POS_MASK, 1, 0,
                                                           -2, 0, 0, 0, 0, 0, 0, 0, 0))
    assert np.array_equal(h.commander.nav.segment, before)
    assert any("not finite" in t for t in h.texts())
    # velocity along the heading (BODY_NED): the vehicle faces east (ENU yaw 0)
    body_vel = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
                | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
    _stream(h, 3.0, lambda: M.MAVLink_set_position_target_local_ned_message(
        0, h.sysid, 1, M.MAV_FRAME_BODY_NED, body_vel, 0, 0, 0, 1.0, 0.5, 0, 0, 0, 0, 0, 0))
    yaw = float(h.plant.state[8])
    fwd, left = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw),
                                                                     math.cos(yaw)])
    v = h.plant.state[3:5]
    assert float(v @ fwd) == pytest.approx(1.0, abs=0.1)
    assert float(v @ left) == pytest.approx(-0.5, abs=0.1)  # +0.5 to the right


def test_offboard_loss_holds_then_lands() -> None:
    h = Harness(profile="api", nav={"COM_OF_LOSS_T": 0.5, "COM_FAIL_ACT_T": 2.0})
    h.take_off(2.0)
    _stream(h, 0.3, _pos_sp(h, 1.0, 0, -2.0))
    h.set_mode(PX4_MAIN_OFFBOARD)
    _stream(h, 2.0, _pos_sp(h, 1.0, 0, -2.0))
    h.run(0.8)
    assert h.commander.mode_name == "Hold"
    assert any("offboard setpoints lost" in t for t in h.texts())
    h.new()
    hb = h.wait_for("HEARTBEAT", timeout=1.5)
    assert hb.system_status == M.MAV_STATE_CRITICAL
    h.run(2.5)
    assert h.commander.mode_name == "Land"
    for _ in range(200):
        h.run(0.1)
        if not h.commander.armed:
            break
    assert not h.commander.armed


def test_offboard_setpoints_back_during_the_hold_resume_offboard() -> None:
    h = Harness(profile="api", nav={"COM_OF_LOSS_T": 0.5, "COM_FAIL_ACT_T": 3.0})
    h.take_off(2.0)
    _stream(h, 0.3, _pos_sp(h, 0, 0, -2.0))
    h.set_mode(PX4_MAIN_OFFBOARD)
    h.run(1.0)
    assert h.commander.mode_name == "Hold"
    _stream(h, 0.5, _pos_sp(h, 0, 0, -2.5))
    assert h.commander.mode_name == "Offboard"


def _heartbeat(h: Harness):
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def test_ground_station_loss_holds_then_returns() -> None:
    h = Harness(nav={"COM_DL_LOSS_T": 2.0, "COM_FAIL_ACT_T": 1.0, "NAV_DLL_ACT": 2})
    h.send(_heartbeat(h))
    h.take_off(2.0, settle=0.0)
    c = h.commander
    lat, lon, alt = c.origin.to_global(4.0, 0.0, 2.0)
    for _ in range(10):  # fly away while the link is there
        h.send(_heartbeat(h))
        h.run(0.5)
    h.ack(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, lon, alt)
    for _ in range(12):
        h.send(_heartbeat(h))
        h.run(0.5)
    assert c.mode_name == "Hold"
    h.run(2.2)  # silence: link lost -> Hold, then Return
    assert any("ground station link lost" in t for t in h.texts())
    h.run(1.0)
    assert c.mode_name == "Return"
    for _ in range(300):
        h.run(0.1)
        if not c.armed:
            break
    assert not c.armed and h.pos[0:2] == pytest.approx([0, 0], abs=0.3)


def test_ground_station_back_during_the_hold_resumes() -> None:
    h = Harness(nav={"COM_DL_LOSS_T": 1.0, "COM_FAIL_ACT_T": 5.0, "NAV_DLL_ACT": 3})
    h.send(_heartbeat(h))
    h.take_off(2.0, settle=0.0)
    h.send(_heartbeat(h))
    h.set_mode(PX4_MAIN_POSCTL)
    h.run(1.5)
    assert h.commander.mode_name == "Hold" and h.commander.failsafe is not None
    h.send(_heartbeat(h))
    h.run(0.1)
    assert h.commander.mode_name == "Position" and h.commander.failsafe is None
    assert any("regained" in t for t in h.texts())


def test_link_loss_timeout_scales_with_speed() -> None:
    h = Harness(nav={"COM_DL_LOSS_T": 1.0, "COM_FAIL_ACT_T": 0.0, "NAV_DLL_ACT": 3})
    h.vehicle.time_scale = 10.0
    h.send(_heartbeat(h))
    h.take_off(2.0, settle=0.0)
    h.send(_heartbeat(h))
    h.run(5.0)  # 5 s of simulated silence = 0.5 s of wall time at 10x: not lost
    assert h.commander.mode_name == "Hold"
    h.run(6.0)
    assert h.commander.mode_name == "Land"


def _mission_item(h: Harness, seq: int, command: int, frame: int = M.MAV_FRAME_MISSION,
                  p=(0.0, 0.0, 0.0, NAN), enu=None, current: int = 0):
    x = y = 0
    z = 0.0
    if enu is not None:
        lat, lon, _ = h.commander.origin.to_global(enu[0], enu[1], 0.0)
        x, y, z = round(lat * 1e7), round(lon * 1e7), enu[2]
        frame = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return M.MAVLink_mission_item_int_message(h.sysid, 1, seq, frame, command, current, 1, *p,
                                              x, y, z, 0)


def test_mission_with_fold_speed_loiter_and_land_flown_to_the_end() -> None:
    h = Harness()
    h.run(0.1)
    items = [
        _mission_item(h, 0, M.MAV_CMD_NAV_TAKEOFF, p=(0, 0, 0, NAN), enu=(0, 0, 2.0), current=1),
        _mission_item(h, 1, M.MAV_CMD_NAV_WAYPOINT, p=(1.0, 0.3, 0, NAN), enu=(2.0, 0, 2.0)),
        _mission_item(h, 2, MAV_CMD_FOLD, p=(4.0, 0.0, 0, 0)),  # to H
        _mission_item(h, 3, M.MAV_CMD_DO_CHANGE_SPEED, p=(1.0, 1.0, -1, 0)),
        _mission_item(h, 4, M.MAV_CMD_NAV_WAYPOINT, p=(0, 0, 0, NAN), enu=(2.0, 2.0, 2.5)),
        _mission_item(h, 5, MAV_CMD_FOLD, p=(1.0, 0.5, 0, 0)),  # back to X
        _mission_item(h, 6, M.MAV_CMD_NAV_LOITER_TURNS, p=(1.0, 0, 1.0, 0), enu=(2.0, 2.0, 2.5)),
        _mission_item(h, 7, M.MAV_CMD_DO_DIGICAM_CONTROL),  # not supported: skipped
        _mission_item(h, 8, M.MAV_CMD_NAV_LAND, p=(0, 0, 0, NAN), enu=(0.0, 2.0, 0.0)),
    ]
    h.send(M.MAVLink_mission_count_message(h.sysid, 1, len(items), 0))
    for _ in range(20):
        for m in h.new("MISSION_REQUEST_INT"):
            h.send(items[m.seq])
    assert h.vehicle.missions.plans[0] and len(h.commander.mission.items) == len(items)
    flag = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert h.ack(M.MAV_CMD_DO_SET_MODE, flag, PX4_MAIN_AUTO, PX4_AUTO_MISSION).result == ACCEPTED
    assert h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    configs = set()
    for _ in range(1200):
        h.run(0.1)
        configs.add(h.autopilot.morphing.current_config)
        if not h.commander.armed:
            break
    assert not h.commander.armed, h.texts()
    h.new()
    reached = [m.seq for m in h.received if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 1, 2, 3, 4, 5, 6, 8]
    assert {1, 4} <= configs
    assert h.autopilot.morphing.current_config == 1
    assert h.pos == pytest.approx([0.0, 2.0, 0.0], abs=0.3)
    currents = [m.seq for m in h.received if m.get_type() == "MISSION_CURRENT"]
    # reported as it changes (items done within one step may not show), never going back
    assert currents == sorted(currents) and {0, 1, 4, 6, 8} <= set(currents)
    last = [m for m in h.received if m.get_type() == "MISSION_CURRENT"][-1]
    assert last.mission_state == 5  # MISSION_STATE_COMPLETE
    texts = h.texts()
    assert any("not supported" in t for t in texts)
    assert any("fold to H done" in t for t in texts) and any("fold to X done" in t for t in texts)


@pytest.mark.slow
def test_mission_loiter_time_loiter_unlimited_and_return_flown() -> None:
    """LOITER_TIME holds its 3 s, LOITER_UNLIM holds until the ground station moves the mission
    on, and a RETURN_TO_LAUNCH item flies home and lands."""
    h = Harness()
    h.run(0.1)
    items = [
        _mission_item(h, 0, M.MAV_CMD_NAV_TAKEOFF, p=(0, 0, 0, NAN), enu=(0, 0, 2.0), current=1),
        _mission_item(h, 1, M.MAV_CMD_NAV_LOITER_TIME, p=(3.0, 0, 0, NAN), enu=(2.0, 0, 2.0)),
        _mission_item(h, 2, M.MAV_CMD_NAV_LOITER_UNLIM, p=(0, 0, 0, NAN), enu=(2.0, 2.0, 2.0)),
        _mission_item(h, 3, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, p=(0, 0, 0, 0)),
    ]
    h.send(M.MAVLink_mission_count_message(h.sysid, 1, len(items), 0))
    for _ in range(10):
        for m in h.new("MISSION_REQUEST_INT"):
            h.send(items[m.seq])
    assert len(h.commander.mission.items) == len(items)
    flag = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert h.ack(M.MAV_CMD_DO_SET_MODE, flag, PX4_MAIN_AUTO, PX4_AUTO_MISSION).result == ACCEPTED
    assert h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    at_loiter, reached = [], []
    for _ in range(600):  # 60 s: to the loiter point, 3 s there, on to the unlimited loiter
        h.run(0.1)
        if np.linalg.norm(h.pos - [2.0, 0.0, 2.0]) < 0.1:
            at_loiter.append(h.loop.t_us)
        reached += [m.seq for m in h.new("MISSION_ITEM_REACHED")]
        if 2 in reached:
            break
    assert reached == [0, 1, 2], h.texts()
    # within 10 cm: the 3 s of the hold plus the end of the approach and the start of leaving
    assert 3.0 <= (at_loiter[-1] - at_loiter[0]) / 1e6 <= 4.0
    h.run(20.0)  # unlimited: still there, still in the mission, at item 2
    assert h.commander.mode_name == "Mission"
    assert h.pos == pytest.approx([2.0, 2.0, 2.0], abs=0.1)
    assert h.new("MISSION_ITEM_REACHED") == []
    assert h.ack(M.MAV_CMD_DO_SET_MISSION_CURRENT, 3).result == ACCEPTED
    modes = set()
    for _ in range(600):
        h.run(0.1)
        modes.add(h.commander.mode_name)
        if not h.commander.armed:
            break
    assert "Return" in modes and not h.commander.armed, h.texts()
    assert h.pos == pytest.approx([0.0, 0.0, 0.0], abs=0.3)


def test_mission_pauses_on_hold_and_resumes() -> None:
    h = Harness()
    h.run(0.1)
    items = [_mission_item(h, 0, M.MAV_CMD_NAV_TAKEOFF, enu=(0, 0, 2.0), current=1),
             _mission_item(h, 1, M.MAV_CMD_NAV_WAYPOINT, enu=(6.0, 0, 2.0)),
             _mission_item(h, 2, M.MAV_CMD_NAV_WAYPOINT, enu=(6.0, 6.0, 2.0))]
    h.send(M.MAVLink_mission_count_message(h.sysid, 1, len(items), 0))
    for _ in range(10):
        for m in h.new("MISSION_REQUEST_INT"):
            h.send(items[m.seq])
    h.set_mode(PX4_MAIN_AUTO, PX4_AUTO_MISSION)
    h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    h.run(6.0)
    assert h.commander.mission.seq == 1
    h.set_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER)
    h.run(4.0)
    paused = h.pos
    assert 0.5 < paused[0] < 5.5 and np.linalg.norm(h.plant.state[3:6]) < 0.1
    mc = h.wait_for("MISSION_CURRENT", timeout=1.5)
    assert mc.mission_state == 4  # PAUSED
    h.set_mode(PX4_MAIN_AUTO, PX4_AUTO_MISSION)
    h.run(20.0)
    assert h.pos == pytest.approx([6.0, 6.0, 2.0], abs=0.3)


def test_orbit_circles_the_centre() -> None:
    h = Harness()
    h.take_off(2.0)
    c = h.commander
    lat, lon, _ = c.origin.to_global(2.0, 0.0, 0.0)
    ack = h.ack(M.MAV_CMD_DO_ORBIT, 2.0, 1.0, 0, 1, lat, lon, NAN)
    assert ack.result == ACCEPTED
    h.new()
    hb = h.wait_for("HEARTBEAT", timeout=1.5)
    assert hb.custom_mode == (3 << 16) | (1 << 24)  # POSCTL / ORBIT
    radii = []
    for _ in range(150):
        h.run(0.1)
        if c.mode_name != "Orbit":
            break
        radii.append(math.hypot(h.pos[0] - 2.0, h.pos[1]))
    assert c.mode_name == "Hold"
    assert any("Orbit complete" in t for t in h.texts())
    on_circle = radii[len(radii) // 3:]
    assert min(on_circle) > 1.7 and max(on_circle) < 2.3
    assert h.ack(M.MAV_CMD_DO_ORBIT, 0.1, 1.0, 0, 1, lat, lon, NAN).result == M.MAV_RESULT_DENIED


def test_position_mode_sticks() -> None:
    h = Harness()
    h.take_off(2.0)
    h.set_mode(PX4_MAIN_POSCTL)
    start = h.pos
    for _ in range(60):  # full forward stick for 3 s (heading east)
        h.send(M.MAVLink_manual_control_message(h.sysid, 1000, 0, 500, 0, 0))
        h.run(0.05)
    moved = h.pos - start
    assert moved[0] > 1.2 and abs(moved[1]) < 0.3
    h.run(3.0)  # sticks stale: centred, the vehicle stops and holds
    assert np.linalg.norm(h.plant.state[3:6]) < 0.15
    assert abs(h.pos[2] - start[2]) < 0.3


def test_crash_report_disarms_and_latches() -> None:
    h = Harness()
    h.take_off(2.0, settle=0.1)
    h.commander.report_crash(h.loop.t_us, "hit the ground at 5 m/s")
    assert not h.commander.armed and h.commander.crashed
    assert h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED
    h.new()
    hb = h.wait_for("HEARTBEAT", timeout=1.5)
    assert hb.system_status == M.MAV_STATE_EMERGENCY
