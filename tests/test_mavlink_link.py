"""The link layer: our encoder produces pymavlink's bytes, the parser drops and counts bad
frames without losing the good ones, routing, and the two messages pymavlink lacks."""

from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.mavlink import dialect
from autopilot.mavlink.link import MAX_BATCH, Link, _packer_of, addressed_to_us


def _link(out: list[bytes] | None = None) -> Link:
    sink = out if out is not None else []
    return Link("t", "gcs", 7, sink.append)


def _reference_frames(msgs: list, sysid: int = 7) -> list[bytes]:
    mav = mavlink.MAVLink(None, sysid, 1)
    frames = []
    for i, m in enumerate(msgs):
        mav.seq = i % 256
        frames.append(bytes(m.pack(mav)))
    return frames


SAMPLES = [
    mavlink.MAVLink_heartbeat_message(2, 12, 157, 50593792, 4, 3),
    mavlink.MAVLink_attitude_message(1234, 0.1, -0.2, 3.0, 0.01, 0.0, -0.5),
    mavlink.MAVLink_statustext_message(4, b"Arming denied: not level", 0, 0),
    mavlink.MAVLink_param_value_message(b"MIS_TAKEOFF_ALT", 2.5, 9, 80, 33),
    mavlink.MAVLink_actuator_output_status_message(99, 255, [300.0] * 4 + [0.78] * 4 + [0.0] * 24),
    mavlink.MAVLink_home_position_message(473977420, 85455940, 488000, 0.0, 0.0, -0.0,
                                          [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 5),
    mavlink.MAVLink_named_value_float_message(10, b"FOLD_CFG", 4.0),
    mavlink.MAVLink_command_ack_message(31010, 5, 42, 0, 255, 190),
    mavlink.MAVLink_mission_item_int_message(255, 190, 3, 6, 16, 0, 1, 0.0, 0.5, 0.0, float("nan"),
                                             473977420, 85455940, 2.0, 0),
    mavlink.MAVLink_battery_status_message(0, 1, 1, 32767, [4000] * 4 + [65535] * 6, 1200, 10,
                                           -1, 97),
]


def test_encoder_writes_exactly_pymavlinks_frames() -> None:
    out: list[bytes] = []
    link = _link(out)
    for m in SAMPLES:
        link.send(m)
        link.flush()
    assert out == _reference_frames(SAMPLES)


def test_batches_are_split_below_the_datagram_limit_and_parse_back() -> None:
    out: list[bytes] = []
    link = _link(out)
    for i in range(200):
        link.send(mavlink.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    link.flush()
    assert len(out) > 1 and all(len(d) <= MAX_BATCH for d in out)
    parser = mavlink.MAVLink(None)
    got = []
    for d in out:
        got += parser.parse_buffer(d) or []
    assert [m.time_boot_ms for m in got] == list(range(200))
    assert [m.get_seq() for m in got] == [i % 256 for i in range(200)]


def test_protocol_version_and_command_cancel_definitions() -> None:
    # CRC_EXTRA published with common.xml's definitions
    assert dialect.PROTOCOL_VERSION.crc_extra == 217
    assert dialect.COMMAND_CANCEL.crc_extra == 14
    # the algorithm reproduces pymavlink's generated values
    attitude = [("uint32_t", "time_boot_ms", 1)] + [("float", n, 1) for n in (
        "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")]
    assert dialect.crc_extra("ATTITUDE", attitude) == mavlink.MAVLink_attitude_message.crc_extra
    out: list[bytes] = []
    link = _link(out)
    link.send(dialect.PROTOCOL_VERSION.encode(version=200, min_version=100, max_version=200))
    link.flush()
    definition, fields = dialect.decode_extra(out[0])
    assert definition.msg_id == 300 and fields["max_version"] == 200


def test_parser_keeps_good_frames_around_bad_ones_and_counts() -> None:
    frames = _reference_frames(SAMPLES, sysid=255)
    bad_crc = bytearray(frames[1])
    bad_crc[-1] ^= 0xFF
    truncated = frames[2][:-5]
    unknown = bytearray(frames[3])
    unknown[7] = 0xEE  # message id 0xEE.. that no dialect knows
    unknown[8] = 0xEE
    garbage = bytes(random.Random(1).randrange(256) for _ in range(40)).replace(b"\xfd", b"\x00"
                                                                                 ).replace(
        b"\xfe", b"\x01")
    data = frames[0] + bytes(bad_crc) + garbage + frames[4] + bytes(unknown) + frames[5] + \
        truncated
    link = _link()
    got = link.parse(data)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "ACTUATOR_OUTPUT_STATUS",
                                           "HOME_POSITION"]
    st = link.stats
    assert st.rx_messages == 3
    assert st.rx_unknown == 1
    assert st.by_reason.get("crc", 0) >= 1
    assert st.by_reason.get("truncated", 0) == 1
    assert st.rx_dropped >= 2  # the bad CRC and the garbage after it are one run


def test_each_datagram_is_parsed_on_its_own() -> None:
    frames = _reference_frames(SAMPLES[:2], sysid=255)
    link = _link()
    assert link.parse(frames[0][:7]) == []  # a truncated frame is dropped, not kept
    assert [m.get_type() for m in link.parse(frames[1])] == ["ATTITUDE"]


def test_mavlink1_frames_are_accepted() -> None:
    mav = mavlink.MAVLink(None, 255, 190)
    frame = bytes(mavlink.MAVLink_param_request_list_message(7, 1).pack(mav, force_mavlink1=True))
    assert frame[0] == 0xFE
    (msg,) = _link().parse(frame)
    assert msg.get_type() == "PARAM_REQUEST_LIST"


@pytest.mark.parametrize(
    ("target_system", "target_component", "expected"),
    [(0, 0, True), (7, 0, True), (7, 1, True), (7, 190, False), (8, 1, False), (0, None, True),
     (7, None, True), (3, None, False)],
)
def test_routing(target_system: int, target_component: int | None, expected: bool) -> None:
    assert addressed_to_us(target_system, target_component, 7) is expected


def test_random_bytes_never_raise() -> None:
    rng = random.Random(5)
    link = _link()
    valid = _reference_frames(SAMPLES, sysid=255)
    for _ in range(3000):
        kind = rng.random()
        if kind < 0.4:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
        else:
            data = bytearray(rng.choice(valid))
            for _ in range(rng.randrange(1, 4)):
                data[rng.randrange(len(data))] = rng.randrange(256)
            data = bytes(data[: rng.randrange(1, len(data) + 1)])
        link.parse(data)
    assert link.stats.rx_dropped > 1000


def test_telemetry_fast_path_writes_pymavlinks_frames() -> None:
    """Every telemetry message, packed from its constructor arguments, is byte for byte what
    pymavlink makes of the same message."""
    from _mav_harness import Harness

    h = Harness(profile="api")
    h.take_off(2.0, settle=0.2)
    tel = h.vehicle.telemetry
    out: list[bytes] = []
    link = _link(out)
    for msg_id, build in tel.builders.items():
        if msg_id in (mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                      300):
            continue
        fields = tel.build(msg_id, h.loop.t_us)
        assert isinstance(fields, tuple), build
        cls, args = fields
        assert _packer_of(cls) is not None, f"{cls.__name__} would not take the fast path"
        out.clear()
        link.seq = 7
        link.send(fields)
        link.flush()
        mav = mavlink.MAVLink(None, 7, 1)
        mav.seq = 7
        assert out == [bytes(cls(*args).pack(mav))], cls.__name__
