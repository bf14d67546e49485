"""The PARAM protocol over the vehicle's tables: complete ordered list, PX4 names, byte-wise
INT32, live changes, refusals answered with the old value and a reason."""

from __future__ import annotations

import math
import struct

import pytest
from _mav_harness import Harness
from pymavlink.dialects.v20 import development as mavlink

PX4_NAMES = ("MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "SYS_AUTOSTART", "CAL_ACC0_ID", "CAL_GYRO0_ID",
             "CAL_MAG0_ID", "MPC_XY_VEL_MAX", "BAT_LOW_THR", "BAT_CRIT_THR", "BAT_EMERGEN_THR",
             "COM_DL_LOSS_T", "NAV_DLL_ACT", "COM_DISARM_LAND", "COM_OF_LOSS_T", "MAV_SYS_ID")


def _int_of(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def _float_bits(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


def _full_list(h: Harness) -> dict[int, object]:
    h.new()
    h.send(mavlink.MAVLink_param_request_list_message(h.sysid, 0))
    h.run(0.2)
    values = {m.param_index: m for m in h.new("PARAM_VALUE")}
    return values


@pytest.fixture(scope="module")
def harness() -> Harness:
    h = Harness()
    h.run(0.1)
    return h


def test_list_is_complete_ordered_and_constant(harness: Harness) -> None:
    values = _full_list(harness)
    count = {m.param_count for m in values.values()}
    assert len(count) == 1
    (n,) = count
    assert sorted(values) == list(range(n))
    names = [values[i].param_id for i in range(n)]
    assert len(set(names)) == n
    for name in PX4_NAMES:
        assert name in names, name
    again = _full_list(harness)
    assert [again[i].param_id for i in range(n)] == names  # indices never move
    # the autopilot's own table comes first, in its order
    assert names[0] == harness.autopilot.params.specs[0].name


def test_int32_byte_wise_and_types(harness: Harness) -> None:
    values = {m.param_id: m for m in _full_list(harness).values()}
    auto = values["SYS_AUTOSTART"]
    assert auto.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert _int_of(auto.param_value) == 4001
    assert _int_of(values["CAL_ACC0_ID"].param_value) != 0
    assert _int_of(values["MAV_SYS_ID"].param_value) == harness.sysid
    alt = values["MIS_TAKEOFF_ALT"]
    assert alt.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert alt.param_value == pytest.approx(2.5)


def test_read_by_name_and_index(harness: Harness) -> None:
    harness.new()
    harness.send(mavlink.MAVLink_param_request_read_message(harness.sysid, 1, b"RTL_RETURN_ALT",
                                                            -1))
    (m,) = harness.new("PARAM_VALUE")
    assert m.param_id == "RTL_RETURN_ALT"
    harness.send(mavlink.MAVLink_param_request_read_message(harness.sysid, 1, b"", m.param_index))
    (m2,) = harness.new("PARAM_VALUE")
    assert m2.param_id == "RTL_RETURN_ALT" and m2.param_index == m.param_index


def test_set_takes_effect_live_and_is_broadcast(harness: Harness) -> None:
    harness.new()
    harness.send(mavlink.MAVLink_param_set_message(harness.sysid, 1, b"MIS_TAKEOFF_ALT", 4.0,
                                                   mavlink.MAV_PARAM_TYPE_REAL32))
    (m,) = harness.new("PARAM_VALUE")
    assert m.param_id == "MIS_TAKEOFF_ALT" and m.param_value == pytest.approx(4.0)
    assert harness.commander.p["MIS_TAKEOFF_ALT"] == 4.0
    # a controller gain reaches the controller's table
    harness.send(mavlink.MAVLink_param_set_message(harness.sysid, 0, b"CTL_KAP_Z", 1.5,
                                                   mavlink.MAV_PARAM_TYPE_REAL32))
    (m,) = harness.new("PARAM_VALUE")
    assert harness.autopilot.params["CTL_KAP_Z"] == 1.5
    # an INT32 set byte-wise
    harness.send(mavlink.MAVLink_param_set_message(harness.sysid, 1, b"NAV_DLL_ACT",
                                                   _float_bits(3),
                                                   mavlink.MAV_PARAM_TYPE_INT32))
    (m,) = harness.new("PARAM_VALUE")
    assert _int_of(m.param_value) == 3 and harness.commander.p["NAV_DLL_ACT"] == 3
    # CTL_TYPE switches the controller live
    harness.send(mavlink.MAVLink_param_set_message(harness.sysid, 1, b"CTL_TYPE", _float_bits(1),
                                                   mavlink.MAV_PARAM_TYPE_INT32))
    harness.new()
    assert harness.autopilot.controller_name == "backstepping"
    harness.send(mavlink.MAVLink_param_set_message(harness.sysid, 1, b"CTL_TYPE", _float_bits(0),
                                                   mavlink.MAV_PARAM_TYPE_INT32))
    assert harness.autopilot.controller_name == "st"


@pytest.mark.parametrize("value", [-5.0, 1e9, math.nan, math.inf])
def test_refused_values_keep_the_old_one_with_a_reason(harness: Harness, value: float) -> None:
    before = harness.commander.p["RTL_RETURN_ALT"]
    harness.new()
    harness.send(mavlink.MAVLink_param_set_message(harness.sysid, 1, b"RTL_RETURN_ALT", value,
                                                   mavlink.MAV_PARAM_TYPE_REAL32))
    msgs = harness.new("PARAM_ERROR", "PARAM_VALUE", "STATUSTEXT")
    values = [m for m in msgs if m.get_type() == "PARAM_VALUE"]
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert len(values) == 1 and values[0].param_value == pytest.approx(before)
    assert harness.commander.p["RTL_RETURN_ALT"] == before
    assert any("RTL_RETURN_ALT" in t for t in texts)
    # PARAM_ERROR first, to the client that asked (MAVSDK ends its request on it), then the
    # unchanged value for the clients that know only PARAM_VALUE
    kinds = [m.get_type() for m in msgs if m.get_type() != "STATUSTEXT"]
    assert kinds == ["PARAM_ERROR", "PARAM_VALUE"]
    (err,) = [m for m in msgs if m.get_type() == "PARAM_ERROR"]
    assert (err.target_system, err.target_component) == (255, 190)
    assert err.param_id == "RTL_RETURN_ALT" and err.param_index == values[0].param_index
    assert err.error == mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE


def test_read_only_and_unknown(harness: Harness) -> None:
    harness.new()
    harness.send(mavlink.MAVLink_param_set_message(harness.sysid, 1, b"SYS_AUTOSTART",
                                                   _float_bits(10016),
                                                   mavlink.MAV_PARAM_TYPE_INT32))
    msgs = harness.new()
    (m,) = [m for m in msgs if m.get_type() == "PARAM_VALUE"]
    assert _int_of(m.param_value) == 4001
    (err,) = [m for m in msgs if m.get_type() == "PARAM_ERROR"]
    assert err.param_id == "SYS_AUTOSTART" and err.error == mavlink.MAV_PARAM_ERROR_READ_ONLY
    harness.send(mavlink.MAVLink_param_set_message(harness.sysid, 1, b"NO_SUCH_PARAM", 1.0,
                                                   mavlink.MAV_PARAM_TYPE_REAL32))
    msgs = harness.new()
    assert not [m for m in msgs if m.get_type() == "PARAM_VALUE"]
    assert any("NO_SUCH_PARAM" in m.text for m in msgs if m.get_type() == "STATUSTEXT")
    (err,) = [m for m in msgs if m.get_type() == "PARAM_ERROR"]
    assert err.param_id == "NO_SUCH_PARAM" and err.param_index == -1
    assert err.error == mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST


def test_not_for_us_is_ignored(harness: Harness) -> None:
    harness.new()
    harness.send(mavlink.MAVLink_param_request_list_message(harness.sysid + 1, 0))
    harness.send(mavlink.MAVLink_param_set_message(harness.sysid, 42, b"MIS_TAKEOFF_ALT", 9.0,
                                                   mavlink.MAV_PARAM_TYPE_REAL32))
    harness.run(0.1)
    assert not harness.new("PARAM_VALUE")
    assert harness.commander.p["MIS_TAKEOFF_ALT"] != 9.0


def test_ctl_type_switches_among_every_controller_and_refuses_the_rest(harness: Harness
                                                                       ) -> None:
    """Each registered controller by its CTL_TYPE value; one past the last is refused with a
    reason, and the vehicle keeps flying the one it had."""
    from autopilot.controllers import controller_names

    def set_ctl_type(value: int) -> tuple[list, list]:
        harness.new()
        harness.send(mavlink.MAVLink_param_set_message(
            harness.sysid, 1, b"CTL_TYPE", _float_bits(value), mavlink.MAV_PARAM_TYPE_INT32))
        msgs = harness.new("PARAM_VALUE", "STATUSTEXT")
        return ([_int_of(m.param_value) for m in msgs if m.get_type() == "PARAM_VALUE"],
                [m.text for m in msgs if m.get_type() == "STATUSTEXT"])

    names = controller_names()
    assert len(names) >= 3
    for value in [*range(1, len(names)), 0]:
        echoed, _ = set_ctl_type(value)
        assert echoed == [value]
        assert harness.autopilot.controller_name == names[value]
    set_ctl_type(2)
    for bad in (len(names), -1):
        echoed, texts = set_ctl_type(bad)
        assert echoed == [2]  # the old value, reported back
        assert any("CTL_TYPE" in t for t in texts)
        assert harness.autopilot.controller_name == names[2]
    set_ctl_type(0)


def test_every_controllers_parameters_are_in_the_list(harness: Harness) -> None:
    from autopilot.controllers import controllers

    names = {m.param_id for m in _full_list(harness).values()}
    for cls in controllers():
        for spec in cls.params:
            assert spec.name in names, (cls.name, spec.name)
