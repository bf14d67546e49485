"""The mission protocol: upload, download, clear, count 0, three independent plans, one upload
at a time, out-of-order and invalid items, legacy messages, retries."""

from __future__ import annotations

import math

import pytest
from _mav_harness import NAN, Harness
from pymavlink.dialects.v20 import development as mavlink

from autopilot.wire import MAV_CMD_FOLD

M = mavlink
MISSION, FENCE, RALLY = 0, 1, 2


def _items(h: Harness, mtype: int = MISSION, n: int = 3) -> list:
    c = h.commander
    out = []
    for i in range(n):
        lat, lon, _ = c.origin.to_global(float(i), 2.0 * i, 0.0)
        out.append(M.MAVLink_mission_item_int_message(
            h.sysid, 1, i, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
            1 if i == 0 else 0, 1, 0.0, 0.5, 0.0, NAN, round(lat * 1e7), round(lon * 1e7),
            2.0 + i, mtype))
    return out


def _upload(h: Harness, items: list, mtype: int = MISSION) -> object:
    """Answer the vehicle's requests like a ground station; returns the final MISSION_ACK."""
    h.new()
    h.send(M.MAVLink_mission_count_message(h.sysid, 1, len(items), mtype))
    for _ in range(len(items) + 5):
        msgs = h.new("MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_REQUEST")
        for m in msgs:
            if m.get_type() == "MISSION_ACK":
                return m
            assert m.get_type() == "MISSION_REQUEST_INT"  # never the legacy request
            assert m.mission_type == mtype
            h.send(items[m.seq])
    msgs = h.new("MISSION_ACK")
    assert msgs
    return msgs[-1]


def _download(h: Harness, mtype: int = MISSION) -> list:
    h.new()
    h.send(M.MAVLink_mission_request_list_message(h.sysid, 1, mtype))
    (count,) = h.new("MISSION_COUNT")
    assert count.mission_type == mtype
    got = []
    for seq in range(count.count):
        h.send(M.MAVLink_mission_request_int_message(h.sysid, 1, seq, mtype))
        (item,) = h.new("MISSION_ITEM_INT")
        got.append(item)
    h.send(M.MAVLink_mission_ack_message(h.sysid, 1, M.MAV_MISSION_ACCEPTED, mtype))
    return got


@pytest.fixture()
def h() -> Harness:
    h = Harness()
    h.run(0.1)
    return h


def test_upload_download_round_trip_and_mission_current(h: Harness) -> None:
    items = _items(h)
    ack = _upload(h, items)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == MISSION
    got = _download(h)
    assert len(got) == 3
    for a, b in zip(items, got, strict=True):
        for f in ("seq", "frame", "command", "x", "y", "z", "param2", "mission_type"):
            assert getattr(a, f) == getattr(b, f), f
        assert math.isnan(b.param4)
    assert len(h.commander.mission.items) == 3
    mc = h.wait_for("MISSION_CURRENT", timeout=1.5)
    assert mc.total == 3 and mc.seq == 0


def test_three_plans_are_independent_and_clear(h: Harness) -> None:
    assert _upload(h, _items(h, MISSION, 2)).type == M.MAV_MISSION_ACCEPTED
    assert _upload(h, _items(h, FENCE, 4), FENCE).type == M.MAV_MISSION_ACCEPTED
    assert _upload(h, _items(h, RALLY, 1), RALLY).type == M.MAV_MISSION_ACCEPTED
    assert [len(_download(h, t)) for t in (MISSION, FENCE, RALLY)] == [2, 4, 1]
    h.new()
    h.send(M.MAVLink_mission_clear_all_message(h.sysid, 1, FENCE))
    (ack,) = h.new("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == FENCE
    assert [len(_download(h, t)) for t in (MISSION, FENCE, RALLY)] == [2, 0, 1]
    # count 0 clears
    assert _upload(h, [], RALLY).type == M.MAV_MISSION_ACCEPTED
    h.send(M.MAVLink_mission_clear_all_message(h.sysid, 1, M.MAV_MISSION_TYPE_ALL))
    assert [len(_download(h, t)) for t in (MISSION, FENCE, RALLY)] == [0, 0, 0]
    assert h.commander.mission.items == []


def test_out_of_order_items_are_requested_again(h: Harness) -> None:
    items = _items(h, n=3)
    h.new()
    h.send(M.MAVLink_mission_count_message(h.sysid, 1, 3, MISSION))
    (req,) = h.new("MISSION_REQUEST_INT")
    assert req.seq == 0
    h.send(items[2])  # wrong one
    (req,) = h.new("MISSION_REQUEST_INT")
    assert req.seq == 0
    h.send(items[0])
    h.send(items[0])  # a duplicate
    reqs = h.new("MISSION_REQUEST_INT")
    assert [r.seq for r in reqs] == [1, 1]
    h.send(items[1])
    h.send(items[2])
    (ack,) = h.new("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_ACCEPTED


def test_one_upload_at_a_time(h: Harness) -> None:
    items = _items(h)
    h.new()
    h.send(M.MAVLink_mission_count_message(h.sysid, 1, 3, MISSION))
    assert h.new("MISSION_REQUEST_INT")
    other = M.MAVLink(None, 245, 190)  # MAVSDK's ids, on the same link
    frame = M.MAVLink_mission_count_message(h.sysid, 1, 2, MISSION).pack(other)
    h.send_bytes(frame)
    (ack,) = h.new("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_DENIED and ack.target_system == 245
    for it in items:  # the first upload still completes
        h.send(it)
    acks = h.new("MISSION_ACK")
    assert acks[-1].type == M.MAV_MISSION_ACCEPTED and acks[-1].target_system == 255


def test_invalid_items_refuse_the_upload_and_keep_the_old_plan(h: Harness) -> None:
    good = _items(h, n=2)
    assert _upload(h, good).type == M.MAV_MISSION_ACCEPTED
    bad_frame = list(_items(h, n=2))
    bad_frame[1] = M.MAVLink_mission_item_int_message(h.sysid, 1, 1, 99, 16, 0, 1, 0, 0, 0, 0,
                                                      0, 0, 0, MISSION)
    ack = _upload(h, bad_frame)
    assert ack.type == M.MAV_MISSION_UNSUPPORTED_FRAME
    bad_fold = list(_items(h, n=2))
    bad_fold[1] = M.MAVLink_mission_item_int_message(h.sysid, 1, 1, M.MAV_FRAME_MISSION,
                                                     MAV_CMD_FOLD, 0, 1, 9.0, 0, 0, 0, 0, 0, 0,
                                                     MISSION)
    assert _upload(h, bad_fold).type == M.MAV_MISSION_INVALID_PARAM1
    bad_lat = list(_items(h, n=2))
    bad_lat[0] = M.MAVLink_mission_item_int_message(h.sysid, 1, 0, 6, 16, 1, 1, 0, 0, 0, 0,
                                                    950_000_000, 0, 2.0, MISSION)
    assert _upload(h, bad_lat).type == M.MAV_MISSION_INVALID_PARAM5_X
    assert len(_download(h)) == 2  # the accepted plan is untouched
    assert any("fold configuration" in t for t in h.texts())


def test_unsupported_item_commands_are_stored(h: Harness) -> None:
    items = _items(h, n=2)
    items[1] = M.MAVLink_mission_item_int_message(h.sysid, 1, 1, M.MAV_FRAME_MISSION,
                                                  M.MAV_CMD_DO_DIGICAM_CONTROL, 0, 1, 0, 0, 0,
                                                  0, 0, 0, 0, MISSION)
    assert _upload(h, items).type == M.MAV_MISSION_ACCEPTED


def test_legacy_item_and_request(h: Harness) -> None:
    c = h.commander
    lat, lon, _ = c.origin.to_global(3.0, 4.0, 0.0)
    legacy = [M.MAVLink_mission_item_message(h.sysid, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                             M.MAV_CMD_NAV_WAYPOINT, 1, 1, 0, 0, 0, NAN, lat,
                                             lon, 5.0, MISSION)]
    assert _upload(h, legacy).type == M.MAV_MISSION_ACCEPTED
    h.new()
    h.send(M.MAVLink_mission_request_message(h.sysid, 1, 0, MISSION))
    (item,) = h.new("MISSION_ITEM")
    assert item.x == pytest.approx(lat, abs=1e-6) and item.y == pytest.approx(lon, abs=1e-6)
    h.send(M.MAVLink_mission_request_int_message(h.sysid, 1, 5, MISSION))
    (ack,) = h.new("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE


def test_silent_client_is_re_requested_then_given_up(h: Harness) -> None:
    h.new()
    h.send(M.MAVLink_mission_count_message(h.sysid, 1, 2, MISSION))
    h.run(5.0)
    msgs = h.new("MISSION_REQUEST_INT", "MISSION_ACK")
    reqs = [m for m in msgs if m.get_type() == "MISSION_REQUEST_INT"]
    assert len(reqs) >= 5 and all(r.seq == 0 for r in reqs)
    assert msgs[-1].get_type() == "MISSION_ACK"
    assert msgs[-1].type == M.MAV_MISSION_OPERATION_CANCELLED
    assert h.vehicle.missions.upload is None


def test_set_current_and_mission_start(h: Harness) -> None:
    assert _upload(h, _items(h)).type == M.MAV_MISSION_ACCEPTED
    h.new()
    h.send(M.MAVLink_mission_set_current_message(h.sysid, 1, 2))
    (mc,) = h.new("MISSION_CURRENT")
    assert mc.seq == 2
    assert h.ack(M.MAV_CMD_DO_SET_MISSION_CURRENT, 1).result == M.MAV_RESULT_ACCEPTED
    assert h.commander.mission.seq == 1
    assert h.ack(M.MAV_CMD_DO_SET_MISSION_CURRENT, 7).result == M.MAV_RESULT_DENIED
    assert h.ack(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_ACCEPTED
    assert h.commander.mode_name == "Mission"
