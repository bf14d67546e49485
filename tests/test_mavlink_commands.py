"""The command protocol on an in-process vehicle: every command gets an ACK from component 1,
bad numbers are refused with a reason and change nothing, the fold command is long-running."""

from __future__ import annotations

import math

import pytest
from _mav_harness import NAN, Harness
from pymavlink.dialects.v20 import development as mavlink

from autopilot.mavlink import dialect
from autopilot.morphing import FoldState
from autopilot.wire import (
    MAV_CMD_FOLD,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_AUTO_TAKEOFF,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    px4_custom_mode,
)

M = mavlink
ACCEPTED, DENIED, UNSUPPORTED = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
TEMP, IN_PROGRESS, FAILED = (M.MAV_RESULT_TEMPORARILY_REJECTED, M.MAV_RESULT_IN_PROGRESS,
                             M.MAV_RESULT_FAILED)
CANCELLED = 6


@pytest.fixture()
def h() -> Harness:
    h = Harness()
    h.run(0.2)
    return h


@pytest.fixture(scope="module")
def flying() -> Harness:
    h = Harness()
    h.take_off(3.0)
    return h


def test_acks_come_from_component_1_to_the_sender(h: Harness) -> None:
    ack = h.ack(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.get_srcSystem() == h.sysid and ack.get_srcComponent() == 1
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert ack.result == ACCEPTED


def test_unknown_commands_are_unsupported_never_silent(h: Harness) -> None:
    for cmd in (M.MAV_CMD_DO_DIGICAM_CONTROL, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 4242, 65000):
        assert h.ack(cmd).result == UNSUPPORTED
    h.new()
    h.command_int(4242, M.MAV_FRAME_GLOBAL_INT)
    (ack,) = h.acks(4242)
    assert ack.result == UNSUPPORTED


def test_broadcast_target_component_is_served_other_components_are_refused(h: Harness) -> None:
    assert h.ack(M.MAV_CMD_REQUEST_MESSAGE, 242, target_component=0).result == ACCEPTED
    ack = h.ack(M.MAV_CMD_REQUEST_MESSAGE, 242, target_component=100)
    assert ack.result == DENIED
    h.new()
    h.send(M.MAVLink_command_long_message(h.sysid + 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    assert not h.acks(400) and not h.commander.armed  # another vehicle's


def test_request_message_answers_and_unsupported_ids(h: Harness) -> None:
    for msg_id, name in ((M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION"),
                         (M.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION"),
                         (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, "EXTENDED_SYS_STATE")):
        h.new()
        h.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id)
        msgs = h.new()
        kinds = [m.get_type() for m in msgs]
        assert kinds.index("COMMAND_ACK") < kinds.index(name)
    av = [m for m in h.received if m.get_type() == "AUTOPILOT_VERSION"][-1]
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert not av.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP
    assert av.flight_sw_version >> 24 == 1
    h.new()
    h.command(M.MAV_CMD_REQUEST_MESSAGE, 300)  # PROTOCOL_VERSION: pymavlink has no class
    msgs = h.new()
    assert any(m.get_type() == "COMMAND_ACK" and m.result == ACCEPTED for m in msgs)
    (pv,) = [m for m in msgs if m.get_type() == "UNKNOWN_300"]
    _definition, fields = dialect.decode_extra(bytes(pv.get_msgbuf()))
    assert (fields["version"], fields["min_version"], fields["max_version"]) == (200, 100, 200)
    for msg_id in (435, 397, 395, 9999):  # standard modes, component metadata: not here
        assert h.ack(M.MAV_CMD_REQUEST_MESSAGE, msg_id).result == UNSUPPORTED
    for bad in (NAN, -1.0, 1.5, math.inf):
        assert h.ack(M.MAV_CMD_REQUEST_MESSAGE, bad).result == DENIED


def test_legacy_requests(h: Harness) -> None:
    for cmd, name in ((M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, "AUTOPILOT_VERSION"),
                      (M.MAV_CMD_GET_HOME_POSITION, "HOME_POSITION")):
        h.new()
        h.command(cmd, 1)
        kinds = [m.get_type() for m in h.new()]
        assert "COMMAND_ACK" in kinds and name in kinds
    assert h.ack(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1).result == ACCEPTED


def test_message_interval_set_get_and_refusals(h: Harness) -> None:
    assert h.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU, 20_000).result == \
        ACCEPTED
    h.new()
    h.run(1.0)
    n = len(h.new("HIGHRES_IMU"))
    assert 48 <= n <= 52
    h.new()
    h.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU)
    (mi,) = h.new("MESSAGE_INTERVAL")
    assert mi.interval_us == 20_000
    assert h.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU, -1).result == \
        ACCEPTED
    h.new()
    h.run(0.5)
    assert not h.new("HIGHRES_IMU")
    h.new()
    h.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU)
    (mi,) = h.new("MESSAGE_INTERVAL")
    assert mi.interval_us == -1
    for args in ((9999, 1000), (NAN, 1000), (M.MAVLINK_MSG_ID_ATTITUDE, -5),
                 (M.MAVLINK_MSG_ID_ATTITUDE, math.inf), (M.MAVLINK_MSG_ID_HEARTBEAT, -1)):
        ack = h.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, *args)
        assert ack.result == DENIED, args
    # 0 restores the profile default (ATTITUDE 15 Hz on the ground-station profile)
    h.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0)
    h.new()
    h.run(1.0)
    assert 14 <= len(h.new("ATTITUDE")) <= 16


def test_arm_disarm_rules(h: Harness) -> None:
    for bad in (NAN, 2.0, -1.0, math.inf):
        ack = h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, bad)
        assert ack.result == DENIED and not h.commander.armed
    assert h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    assert h.commander.armed
    assert h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED  # idempotent
    assert h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == ACCEPTED
    assert not h.commander.armed
    hb = h.wait_for("HEARTBEAT")
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_arming_refused_in_air_disarm_refused_unless_forced(flying: Harness) -> None:
    ack = flying.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == DENIED and flying.commander.armed
    assert any("not landed" in t for t in flying.texts())


def test_force_arm_magic_values() -> None:
    for magic in (21196.0, 2989.0):
        h = Harness()
        h.run(0.2)
        h.ack(MAV_CMD_FOLD, 4)  # arms moving: a normal arm is refused...
        ack = h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == DENIED
        assert any("arms are moving" in t for t in h.texts())
        ack = h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, magic)  # ... a forced one is not
        assert ack.result == ACCEPTED and h.commander.armed


def test_set_mode_both_px4_forms_and_set_mode_message(h: Harness) -> None:
    flag = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    # MAVSDK / pymavlink: p2 main, p3 sub
    assert h.ack(M.MAV_CMD_DO_SET_MODE, flag, PX4_MAIN_POSCTL, 0).result == ACCEPTED
    assert h.commander.mode_name == "Position"
    # QGC's command form: p2 = the full custom_mode
    full = px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER)
    assert h.ack(M.MAV_CMD_DO_SET_MODE, flag, full).result == ACCEPTED
    assert h.commander.mode_name == "Hold"
    # the SET_MODE message (QGC with PX4): no ACK, the heartbeat shows it
    h.send(M.MAVLink_set_mode_message(h.sysid, flag, px4_custom_mode(PX4_MAIN_AUTO,
                                                                      PX4_AUTO_TAKEOFF)))
    hb = h.wait_for("HEARTBEAT")
    assert hb.custom_mode == px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF)
    assert hb.base_mode & flag
    # refusals
    for args in ((0, PX4_MAIN_POSCTL), (flag, 1), (flag, 2), (flag, 7), (flag, NAN),
                 (flag, PX4_MAIN_AUTO, 8)):
        ack = h.ack(M.MAV_CMD_DO_SET_MODE, *args)
        assert ack.result == DENIED, args
    assert h.ack(M.MAV_CMD_DO_SET_MODE, flag, PX4_MAIN_AUTO, PX4_AUTO_MISSION).result == DENIED
    assert any("no mission" in t for t in h.texts())
    ack = h.ack(M.MAV_CMD_DO_SET_MODE, flag, PX4_MAIN_OFFBOARD, 0)
    assert ack.result == TEMP  # no setpoint streamed yet
    assert h.commander.mode_name == "Takeoff"


def test_standard_modes(h: Harness) -> None:
    assert h.ack(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_POSITION_HOLD).result == \
        ACCEPTED
    assert h.commander.mode_name == "Position"
    assert h.ack(M.MAV_CMD_DO_SET_STANDARD_MODE, 99).result == DENIED


def test_takeoff_while_disarmed_then_arm_climbs(h: Harness) -> None:
    ack = h.ack(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, NAN, NAN, NAN, 488.0 + 4.0)  # QGC: AMSL
    assert ack.result == ACCEPTED and h.commander.mode_name == "Takeoff"
    assert not h.commander.armed
    h.run(1.0)
    assert h.pos[2] < 0.05  # waits for arming
    assert h.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    h.run(8.0)
    assert h.commander.mode_name == "Hold"
    assert h.pos[2] == pytest.approx(4.0, abs=0.2)


def test_takeoff_altitude_rules_and_refusals(h: Harness) -> None:
    c = h.commander
    assert h.ack(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN).result == ACCEPTED
    assert c.nav.climb_target == pytest.approx(c.home[2] + c.p["MIS_TAKEOFF_ALT"])
    assert h.ack(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, 0, 0, 6.0).result == ACCEPTED  # relative
    assert c.nav.climb_target == pytest.approx(c.home[2] + 6.0)
    h.new()
    h.command_int(M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, z=7.0)
    assert h.acks(M.MAV_CMD_NAV_TAKEOFF)[0].result == ACCEPTED
    assert c.nav.climb_target == pytest.approx(c.home[2] + 7.0)
    for p7 in (math.inf, 0.1, 2000.0):
        assert h.ack(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, p7).result == DENIED
    h.new()
    h.command_int(M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_BODY_FRD, z=5.0)
    assert h.acks(M.MAV_CMD_NAV_TAKEOFF)[0].result == 9  # UNSUPPORTED_MAV_FRAME


def test_land_rtl_reposition_need_flight(h: Harness) -> None:
    assert h.ack(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN).result == DENIED
    assert h.ack(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == DENIED
    assert h.ack(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, NAN).result == DENIED
    assert h.ack(M.MAV_CMD_DO_ORBIT, 3, 1, 0, 0, NAN, NAN, NAN).result == DENIED
    assert all(not m for m in [h.commander.armed])


def test_reposition_pause_and_change_speed(flying: Harness) -> None:
    h, c = flying, flying.commander
    lat, lon, alt = c.origin.to_global(4.0, 3.0, 3.0)
    assert h.ack(M.MAV_CMD_DO_CHANGE_SPEED, 1, 1.0, -1).result == ACCEPTED
    assert c.nav.cruise == 1.0
    ack = h.ack(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, lon, alt)
    assert ack.result == ACCEPTED and c.mode_name == "Hold"
    h.run(3.0)
    moving = h.plant.state[3:5].copy()
    assert 0.5 < math.hypot(*moving) < 1.15  # at the changed speed
    # QGC's pause: reposition with everything NaN = stop here
    assert h.ack(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, NAN).result == ACCEPTED
    h.run(4.0)
    assert math.hypot(*h.plant.state[3:5]) < 0.1
    stopped = h.pos
    assert 1.0 < stopped[0] < 4.0
    # go on to the target, at the default speed again
    assert h.ack(M.MAV_CMD_DO_CHANGE_SPEED, 1, -2, -1).result == ACCEPTED
    assert c.nav.cruise is None
    h.ack(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, lon, alt)
    h.run(12.0)
    assert h.pos == pytest.approx([4.0, 3.0, 3.0], abs=0.15)
    # refusals: NaN speed, infinite yaw, bad latitude, too fast
    assert h.ack(M.MAV_CMD_DO_CHANGE_SPEED, 1, NAN).result == DENIED
    assert h.ack(M.MAV_CMD_DO_CHANGE_SPEED, 1, 100.0).result == DENIED
    assert h.ack(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.inf, lat, lon, alt).result == DENIED
    assert h.ack(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, 95.0, lon, alt).result == DENIED
    assert h.ack(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, NAN, alt).result == DENIED
    assert h.pos == pytest.approx([4.0, 3.0, 3.0], abs=0.15)  # nothing moved


def test_set_home(flying: Harness) -> None:
    h, c = flying, flying.commander
    v0 = c.home_version
    assert h.ack(M.MAV_CMD_DO_SET_HOME, 1).result == ACCEPTED
    assert c.home_version == v0 + 1
    assert c.home[0:2] == pytest.approx(h.pos[0:2], abs=0.05)
    hp = h.wait_for("HOME_POSITION", timeout=0.5)
    assert hp is not None
    lat, lon, alt = c.origin.to_global(1.0, -1.0, 0.0)
    # COMMAND_LONG carries degrees as float32: about half a metre of resolution
    assert h.ack(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, NAN, lat, lon, alt).result == ACCEPTED
    assert c.home == pytest.approx([1.0, -1.0, 0.0], abs=0.5)
    h.new()
    h.command_int(M.MAV_CMD_DO_SET_HOME, M.MAV_FRAME_GLOBAL_INT, x=round(lat * 1e7),
                  y=round(lon * 1e7), z=alt)
    assert h.acks(M.MAV_CMD_DO_SET_HOME)[0].result == ACCEPTED
    assert c.home == pytest.approx([1.0, -1.0, 0.0], abs=0.02)
    assert h.ack(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, NAN, NAN, NAN, NAN).result == DENIED
    assert c.home == pytest.approx([1.0, -1.0, 0.0], abs=0.02)


def test_fold_long_running_progress_then_accepted(h: Harness) -> None:
    ack = h.ack(MAV_CMD_FOLD, 4, 2.0)  # H over 2 s
    assert ack.result == IN_PROGRESS and ack.progress == 0
    acks = []
    for _ in range(40):
        h.run(0.1)
        acks += h.acks(MAV_CMD_FOLD)
        if acks and acks[-1].result != IN_PROGRESS:
            break
    progress = [a.progress for a in acks if a.result == IN_PROGRESS]
    assert len(progress) >= 10 and progress == sorted(progress) and progress[-1] > 50
    assert acks[-1].result == ACCEPTED
    assert h.autopilot.morphing.current_config == 4
    assert any("fold to H done" in t for t in h.texts())
    nv = h.wait_for("NAMED_VALUE_FLOAT", lambda m: m.name == "FOLD_CFG", timeout=2.0)
    assert nv.value == 4.0
    aos = h.wait_for("ACTUATOR_OUTPUT_STATUS", timeout=1.0)
    assert aos.actuator[4:8] == pytest.approx([math.pi / 2, 0.0, math.pi / 2, 0.0], abs=0.03)
    # already there: accepted at once
    assert h.ack(MAV_CMD_FOLD, 4).result == ACCEPTED


@pytest.mark.parametrize("bad", [0.0, 7.0, -1.0, 2.5, NAN, math.inf])
def test_fold_invalid_configuration_denied(h: Harness, bad: float) -> None:
    ack = h.ack(MAV_CMD_FOLD, bad)
    assert ack.result == DENIED
    assert h.autopilot.morphing.state is not FoldState.MOVING
    assert any("invalid configuration" in t for t in h.texts())


def test_fold_bad_transition_time_denied(h: Harness) -> None:
    for bad in (-1.0, math.inf, 100.0):
        assert h.ack(MAV_CMD_FOLD, 2, bad).result == DENIED
    assert h.autopilot.morphing.state is not FoldState.MOVING


def test_fold_second_request_rejected_retransmission_in_progress_cancel(h: Harness) -> None:
    assert h.ack(MAV_CMD_FOLD, 5, 3.0).result == IN_PROGRESS
    h.run(0.3)
    assert h.ack(MAV_CMD_FOLD, 2).result == TEMP
    assert h.ack(MAV_CMD_FOLD, 5, 3.0).result == IN_PROGRESS  # the same again: idempotent
    h.new()
    from autopilot.mavlink.dialect import COMMAND_CANCEL

    h.send(COMMAND_CANCEL.encode(target_system=h.sysid, target_component=1,
                                 command=MAV_CMD_FOLD))
    final = [a for a in h.acks(MAV_CMD_FOLD) if a.result != IN_PROGRESS]
    assert final and final[-1].result == CANCELLED
    morph = h.autopilot.morphing
    assert morph.state is FoldState.FAILED and morph.reason == "cancelled"
    h.run(0.5)
    assert not [a for a in h.acks(MAV_CMD_FOLD)]  # nothing more about it


def test_fold_command_denied_for_a_configuration_it_cannot_hover_in() -> None:
    """MORPH_HOV_MRG 0.7: T, whose front rotors hover at 74 % of omega_max, is refused."""
    h = Harness()
    h.run(0.2)
    h.send(M.MAVLink_param_set_message(h.sysid, 1, b"MORPH_HOV_MRG", 0.7,
                                       M.MAV_PARAM_TYPE_REAL32))
    ack = h.ack(MAV_CMD_FOLD, 5)
    assert ack.result == DENIED
    assert any("omega_max" in t for t in h.texts()), h.texts()
    h.run(1.0)
    assert not h.acks(MAV_CMD_FOLD)  # one final answer
    assert h.autopilot.morphing.state is not FoldState.MOVING
    assert h.autopilot.morphing.current_config == 1


@pytest.mark.slow
def test_fold_command_fails_when_the_arms_do_not_get_there() -> None:
    """Servo amplifier limited to 0.02 V: the arms crawl and miss the settling timeout."""
    from sitl.config import Actuators, SimConfig

    h = Harness(config=SimConfig(actuators=Actuators(servo_v_max=0.02)))
    h.run(0.2)
    assert h.ack(MAV_CMD_FOLD, 4).result == IN_PROGRESS
    final = h.wait_for("COMMAND_ACK", lambda m: m.command == MAV_CMD_FOLD
                       and m.result != IN_PROGRESS, timeout=10.0)
    assert final is not None and final.result == FAILED
    assert any(t.startswith("Fold failed") and "did not reach" in t for t in h.texts()), \
        h.texts()
    h.run(1.0)
    assert not h.acks(MAV_CMD_FOLD)  # one final answer
    assert h.autopilot.morphing.state is FoldState.FAILED


def test_fold_that_cannot_hover_is_denied(flying: Harness) -> None:
    # all four arms folded in one direction leaves no hover solution? Find one that fails.
    from autopilot.allocation import hover_feasible

    morph = flying.autopilot.morphing
    sigma = morph.sigma_setpoint.copy()
    bad_arm = None
    for arm in range(4):
        for angle in (0.0, math.pi):
            test = sigma.copy()
            test[arm] = angle
            ok, _ = hover_feasible(test, flying.autopilot.airframe, 0.95)
            if not ok:
                bad_arm = (arm, angle)
                break
        if bad_arm:
            break
    if bad_arm is None:
        pytest.skip("every single-arm extreme can hover with this airframe")
    arm, angle = bad_arm
    value = -1.0 + 2.0 * angle / math.pi
    params = [NAN] * 6
    params[arm] = value
    ack = flying.ack(M.MAV_CMD_DO_SET_ACTUATOR, *params, 0)
    assert ack.result == DENIED
    assert any("cannot hover" in t for t in flying.texts())


def test_set_actuator_moves_one_arm(h: Harness) -> None:
    ack = h.ack(M.MAV_CMD_DO_SET_ACTUATOR, NAN, 0.0, NAN, NAN, NAN, NAN, 0)
    assert ack.result == ACCEPTED
    h.run(1.5)
    assert h.plant.state[17] == pytest.approx(math.pi / 2, abs=0.03)
    for args in ((NAN,) * 6 + (0,), (2.0, NAN, NAN, NAN, NAN, NAN, 0),
                 (NAN, NAN, NAN, NAN, 0.5, NAN, 0), (0.1, NAN, NAN, NAN, NAN, NAN, 1),
                 (0.1, 0.2, NAN, NAN, NAN, NAN, 0), (math.inf, NAN, NAN, NAN, NAN, NAN, 0)):
        assert h.ack(M.MAV_CMD_DO_SET_ACTUATOR, *args).result == DENIED, args


def test_flight_termination(flying: Harness) -> None:
    h = Harness()
    h.take_off(2.0, settle=0.2)
    assert h.ack(M.MAV_CMD_DO_FLIGHTTERMINATION, 1).result == ACCEPTED
    assert not h.commander.armed


def test_mission_commands_without_mission(h: Harness) -> None:
    assert h.ack(M.MAV_CMD_MISSION_START, 0, 0).result == DENIED
    assert h.ack(M.MAV_CMD_DO_SET_MISSION_CURRENT, 3).result == DENIED
    assert h.ack(M.MAV_CMD_DO_SET_MISSION_CURRENT, NAN).result == DENIED


def test_ping_and_timesync(h: Harness) -> None:
    h.new()
    h.send(M.MAVLink_ping_message(123456, 7, 0, 0))
    (p,) = h.new("PING")
    assert (p.time_usec, p.seq, p.target_system, p.target_component) == (123456, 7, 255, 190)
    h.send(M.MAVLink_timesync_message(0, 987654321))
    (ts,) = h.new("TIMESYNC")
    assert ts.ts1 == 987654321 and ts.tc1 == h.loop.t_us * 1000
    h.send(M.MAVLink_timesync_message(5, 987654321))  # a response: not answered
    assert not h.new("TIMESYNC")


def test_ftp_requests_get_a_nak(h: Harness) -> None:
    request = [0] * 251
    request[0:2] = [5, 0]  # seq 5
    request[3] = 4  # OpenFileRO
    h.new()
    h.send(M.MAVLink_file_transfer_protocol_message(0, h.sysid, 1, request))
    (reply,) = h.new("FILE_TRANSFER_PROTOCOL")
    p = reply.payload
    assert (p[0], p[3], p[4], p[5], p[12]) == (6, 129, 1, 4, 10)  # NAK, FileNotFound


@pytest.mark.parametrize("world", ["paper", "realistic"])
def test_qgroundcontrol_connect_sequence(world: str) -> None:
    """QGC's initial connect (reference §1.10): autopilot version, protocol version, standard
    modes (a fast UNSUPPORTED), component information (UNSUPPORTED), the parameter list to
    component 0, then the mission, fence and rally counts; all answered at once. In the
    realistic world (``morphquad sitl``'s default) the vehicle flies on its EKF: ready to fly
    once it has converged, as QGC waits for it."""
    from sitl.config import load_config

    config = load_config(None, world)
    h = Harness(config=config, estimator=config.estimator)
    h.run(0.2)
    answers = {}
    for msg_id in (148, 300, 435, 397, 395):
        h.new()
        h.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id)
        answers[msg_id] = [m for m in h.new() if m.get_type() != "STATUSTEXT"]
    assert answers[148][0].result == ACCEPTED and answers[148][1].get_type() == \
        "AUTOPILOT_VERSION"
    assert answers[300][0].result == ACCEPTED and answers[300][1].get_type() == "UNKNOWN_300"
    for msg_id in (435, 397, 395):
        assert answers[msg_id][0].result == UNSUPPORTED
    h.send(M.MAVLink_param_request_list_message(h.sysid, 0))
    h.run(0.2)
    values = h.new("PARAM_VALUE")
    assert values and len({v.param_index for v in values}) == values[0].param_count
    for mtype in (0, 1, 2):
        h.send(M.MAVLink_mission_request_list_message(h.sysid, 1, mtype))
        (count,) = h.new("MISSION_COUNT")
        assert count.count == 0 and count.mission_type == mtype
    caps = answers[148][1].capabilities
    assert caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    assert caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    prearm = M.MAV_SYS_STATUS_PREARM_CHECK
    sys_status = h.wait_for("SYS_STATUS", timeout=1.5)
    assert sys_status.onboard_control_sensors_enabled & prearm
    # ready to fly: at once on the exact state, within the EKF's convergence (~3 s) on it
    ready = h.wait_for("SYS_STATUS", lambda m: m.onboard_control_sensors_health & prearm,
                       timeout=1.5 if world == "paper" else 10.0)
    assert ready is not None
    gps = h.wait_for("GPS_RAW_INT", timeout=1.5)
    assert gps.fix_type >= 3 and gps.satellites_visible > 5
    h.close()


def test_long_statustext_is_sent_in_chunks(h: Harness) -> None:
    h.new()
    h.vehicle.text(None, "x" * 60 + " the end of a long reason", M.MAV_SEVERITY_WARNING)
    h.run(0.002)  # queued; the next tick writes it
    chunks = h.new("STATUSTEXT")
    assert len(chunks) == 2
    assert {c.id for c in chunks} != {0} and len({c.id for c in chunks}) == 1
    assert [c.chunk_seq for c in chunks] == [0, 1]
    assert "".join(c.text for c in chunks) == "x" * 60 + " the end of a long reason"
    h.vehicle.text(None, "y" * 50)  # exactly one field: one chunk, no id needed
    h.run(0.002)
    (one,) = h.new("STATUSTEXT")
    assert one.id == 0 and one.text == "y" * 50


# --- every command of the dialect ---------------------------------------------------------------

#: every MAV_CMD of the dialect the vehicle speaks, the fold command (MAV_CMD_USER_1) included
EVERY_COMMAND = sorted(k for k, v in M.enums["MAV_CMD"].items() if not v.name.endswith("ENUM_END"))
REFUSALS = (DENIED, TEMP, FAILED)
#: simulated time a command may run (a fold: its IN_PROGRESS updates) before its final ACK
FINAL_WITHIN_S = 10.0
#: simulated time after the final ACK in which no second final ACK may come
QUIET_AFTER_S = 0.5


def _answers(h: Harness, command: int, send) -> tuple[list, list[str]]:
    """Send a command; (its COMMAND_ACKs, the STATUSTEXTs) until QUIET_AFTER_S after its
    final ACK (or FINAL_WITHIN_S without one)."""
    h.new()
    send()
    acks, texts, end = [], [], h.loop.t_us + int(FINAL_WITHIN_S * 1e6)
    while h.loop.t_us < end:
        for m in h.new("COMMAND_ACK", "STATUSTEXT"):
            if m.get_type() == "STATUSTEXT":
                texts.append(m.text)
            elif m.command == command:
                acks.append(m)
                if m.result != IN_PROGRESS:
                    end = min(end, h.loop.t_us + int(QUIET_AFTER_S * 1e6))
        h.run(0.05)
    return acks, texts


def _wrong(h: Harness, command: int, send) -> str | None:
    """What is wrong with a command's answers: exactly one final ACK (IN_PROGRESS only before
    it), addressed to the sender, and a STATUSTEXT reason with a refusal."""
    acks, texts = _answers(h, command, send)
    results = [a.result for a in acks]
    finals = [r for r in results if r != IN_PROGRESS]
    name = M.enums["MAV_CMD"][command].name
    if len(finals) != 1 or results[-1] == IN_PROGRESS:
        return f"{name}: ACK results {results}"
    if any((a.target_system, a.target_component) != (255, 190) for a in acks):
        return f"{name}: ACK not addressed to the sender"
    if finals[0] in REFUSALS and not texts:
        return f"{name}: refused ({finals[0]}) without a STATUSTEXT reason"
    return None


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["COMMAND_LONG", "COMMAND_INT"])
def test_every_command_of_the_dialect_gets_exactly_one_final_ack(kind: str) -> None:
    """All of MAV_CMD on the ground (zeros for every parameter), by COMMAND_LONG and
    COMMAND_INT (MAV_FRAME_GLOBAL_INT)."""
    h = Harness()
    h.run(0.2)
    send = {"COMMAND_LONG": lambda c: h.command(c),
            "COMMAND_INT": lambda c: h.command_int(c, M.MAV_FRAME_GLOBAL_INT)}[kind]
    wrong = [w for c in EVERY_COMMAND if (w := _wrong(h, c, lambda c=c: send(c)))]
    assert wrong == [], f"{len(wrong)} of {len(EVERY_COMMAND)} commands"


@pytest.mark.slow
def test_every_command_of_the_dialect_gets_exactly_one_final_ack_in_flight() -> None:
    """All of MAV_CMD by COMMAND_LONG to a flying vehicle, with MAVLink's 'unchanged' (NaN)
    for every parameter; what a command changes (a landing, a termination) the next ones meet.
    """
    h = Harness()
    h.take_off(2.5)
    wrong = [w for c in EVERY_COMMAND if (w := _wrong(h, c, lambda c=c: h.command(c, *[NAN] * 7)))]
    assert wrong == [], f"{len(wrong)} of {len(EVERY_COMMAND)} commands"


def test_sim_state_is_the_truth_beside_the_estimate() -> None:
    """SIM_STATE carries the plant's state (ArduPilot SITL's message): streamed on the API
    link, asked for on the ground station's; in the realistic world it is not the EKF's."""
    from sitl.config import load_config

    api = Harness("api")
    try:
        api.run(1.0)
        assert len(api.new("SIM_STATE")) == 11  # 10 Hz by default: at 0, 0.1, ... 1.0 s
    finally:
        api.close()
    h = Harness(config=load_config(None, "realistic"), estimator="ekf")
    try:
        h.run(4.0)
        assert h.new("SIM_STATE") == []  # not a ground station stream by default
        assert h.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SIM_STATE,
                     50_000).result == M.MAV_RESULT_ACCEPTED
        h.run(0.5)
        msgs = h.new("SIM_STATE")
        assert len(msgs) == 10
        m, s = msgs[-1], h.plant.state
        # the truth of the last tick sent, a vehicle standing still (FLU roll is FRD roll,
        # pitch changes sign, ENU yaw 0 faces east: NED yaw 90 deg)
        assert m.roll == pytest.approx(s[6], abs=1e-6) and m.pitch == pytest.approx(-s[7], abs=1e-6)
        assert m.yaw == pytest.approx(math.pi / 2 - s[8], abs=1e-6)
        assert math.hypot(m.q1, m.q2, m.q3, m.q4) == pytest.approx(1.0, abs=1e-6)
        assert m.q1 == pytest.approx(math.cos(m.yaw / 2), abs=1e-4)
        assert (m.vn, m.ve, m.vd) == pytest.approx((s[4], s[3], -s[5]), abs=1e-6)
        assert (m.xacc, m.yacc, m.zacc) == pytest.approx((0.0, 0.0, -9.81), abs=1e-3)
        lat, lon, alt = h.commander.origin.to_global(*s[0:3])
        assert (m.lat_int, m.lon_int) == (round(lat * 1e7), round(lon * 1e7))
        assert m.alt == pytest.approx(alt, abs=1e-3)
        est = h.autopilot.state
        assert abs(est[6] - s[6]) > 1e-4  # ATTITUDE's estimate is another thing
    finally:
        h.close()
