"""Bounded fuzzing of a running ``morphquad sitl``, as the README words it: "Malformed packets
are dropped and counted; a fuzz test sends 30 000 of them."

First exactly ``MALFORMED`` malformed datagrams (random bytes, valid frames with a byte changed,
truncated or with garbage around them; each one checked with pymavlink to hold no valid
frame), then ``VALID`` datagrams of valid frames with random field values (NaN, infinities,
huge numbers, wrong targets) of every message the vehicle handles. Both are bounded by a
generous wall-clock cap that fails the test if reached, never shortens it. The process must
survive without a traceback, keep its loop going, still answer, and its own summary must count
every malformed datagram that reached it as dropped (the kernel's drop count of its sockets,
from /proc/net/udp, says how many did not reach it) and every valid frame as a message."""

from __future__ import annotations

import math
import os
import random
import re
import socket
import time

import pytest
from _sitl_process import sitl

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import development as M  # noqa: E402

from autopilot.wire import MAV_CMD_FOLD  # noqa: E402

pytestmark = pytest.mark.slow  # every test here runs a vehicle process or flight

MALFORMED = 30_000
VALID = 10_000
#: wall-clock cap on sending each batch; reaching it fails the test [s]
SEND_CAP_S = 180.0
#: datagrams sent between pauses that let the vehicle drain its sockets
BURST = 200

NUMBERS = [0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e38, -1e38, 3.0e9, 0.5, 21196.0,
           65536.0, 67371008.0, 393216.0, 2.0**31]
COMMANDS = [400, 22, 21, 20, 176, 262, 192, 34, 178, 179, 300, 224, 193, 512, 511, 510, 520, 519,
            410, 185, 187, MAV_CMD_FOLD, 246, 0, 65535]


def _num(rng: random.Random) -> float:
    return rng.choice(NUMBERS) if rng.random() < 0.6 else rng.uniform(-1e4, 1e4)


def _int(rng: random.Random, bits: int, signed: bool = False) -> int:
    if signed:
        return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))
    return rng.randrange(2**bits)


def _valid_messages(rng: random.Random, sysid: int) -> list:
    target = rng.choice([sysid, sysid, 0, 99])
    comp = rng.choice([1, 1, 0, 77])
    f = [_num(rng) for _ in range(16)]
    mt = rng.choice([0, 1, 2, 255, 7])
    return [
        M.MAVLink_command_long_message(target, comp, rng.choice(COMMANDS), _int(rng, 8), *f[:7]),
        M.MAVLink_command_int_message(target, comp, _int(rng, 8), rng.choice(COMMANDS), 0, 0,
                                      *f[:4], _int(rng, 32, True), _int(rng, 32, True), f[4]),
        M.MAVLink_set_mode_message(target, _int(rng, 8), _int(rng, 32)),
        M.MAVLink_param_set_message(target, comp, rng.choice([b"MIS_TAKEOFF_ALT", b"CTL_TYPE",
                                                              b"NAV_DLL_ACT", b"X" * 16, b""]),
                                    f[5], rng.choice([6, 9, 1, 0, 200])),
        M.MAVLink_param_request_read_message(target, comp, b"RTL_RETURN_ALT",
                                             rng.choice([-1, 0, 5, 30000, -30000])),
        M.MAVLink_param_request_list_message(target, comp),
        M.MAVLink_mission_count_message(target, comp, _int(rng, 16), mt),
        M.MAVLink_mission_item_int_message(target, comp, _int(rng, 16), _int(rng, 8),
                                           rng.choice([16, 22, 21, 18, MAV_CMD_FOLD, 177, 5000]),
                                           _int(rng, 8), _int(rng, 8), *f[6:10],
                                           _int(rng, 32, True), _int(rng, 32, True), f[10], mt),
        M.MAVLink_mission_item_message(target, comp, _int(rng, 16), _int(rng, 8), 16, 0, 1,
                                       *f[:7], mt),
        M.MAVLink_mission_request_int_message(target, comp, _int(rng, 16), mt),
        M.MAVLink_mission_request_list_message(target, comp, mt),
        M.MAVLink_mission_clear_all_message(target, comp, mt),
        M.MAVLink_mission_set_current_message(target, comp, _int(rng, 16)),
        M.MAVLink_mission_ack_message(target, comp, _int(rng, 8), mt),
        M.MAVLink_set_position_target_local_ned_message(
            0, target, comp, rng.choice([1, 7, 8, 9, 12, 0, 33]), _int(rng, 16), *f[:11]),
        M.MAVLink_set_position_target_global_int_message(
            0, target, comp, rng.choice([5, 6, 11, 0, 1]), _int(rng, 16), _int(rng, 32, True),
            _int(rng, 32, True), *f[:9]),
        M.MAVLink_manual_control_message(target, _int(rng, 16, True), _int(rng, 16, True),
                                         _int(rng, 16, True), _int(rng, 16, True), _int(rng, 16)),
        M.MAVLink_heartbeat_message(_int(rng, 8), _int(rng, 8), _int(rng, 8), _int(rng, 32),
                                    _int(rng, 8), 3),
        M.MAVLink_ping_message(_int(rng, 64), _int(rng, 32), rng.choice([0, sysid]), 0),
        M.MAVLink_timesync_message(_int(rng, 63, True), _int(rng, 63, True)),
        M.MAVLink_request_data_stream_message(target, comp, _int(rng, 8), _int(rng, 16), 1),
        M.MAVLink_set_attitude_target_message(0, target, comp, 0, [f[0], f[1], f[2], f[3]], 0, 0,
                                              0, 0.5),
    ]


def _malformed(rng: random.Random, frames: list[bytes], checker) -> bytes:
    """A datagram holding no valid MAVLink frame (pymavlink finds none in it)."""
    while True:
        r = rng.random()
        if r < 0.3 or not frames:
            data = rng.randbytes(rng.randrange(1, 400))
        else:
            frame = bytearray(rng.choice(frames))
            for _ in range(rng.randrange(1, 5)):
                i = rng.randrange(len(frame))
                frame[i] ^= rng.randrange(1, 256)  # a change, never the same byte
            if r < 0.6:
                frame = frame[:rng.randrange(1, len(frame))]
            data = rng.randbytes(rng.randrange(0, 8)) + bytes(frame) + \
                rng.randbytes(rng.randrange(0, 8))
        checker.buf = bytearray()
        try:
            msgs = checker.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink raising on it: malformed too
            msgs = []
        if all(m.get_type() == "BAD_DATA" for m in msgs):
            return data


def _kernel_drops(ports: tuple[int, ...]) -> int:
    """Datagrams the kernel dropped for the UDP sockets bound to ``ports`` on 127.0.0.1."""
    total = 0
    with open("/proc/net/udp") as f:
        next(f)
        for line in f:
            fields = line.split()
            host, port = fields[1].split(":")
            if host == "0100007F" and int(port, 16) in ports:
                total += int(fields[-1])
    return total


def _send(sock: socket.socket, datagrams, ports: tuple[int, ...], rng: random.Random) -> int:
    end = time.monotonic() + SEND_CAP_S
    sent = 0
    for data in datagrams:
        sock.sendto(data, ("127.0.0.1", rng.choice(ports)))
        sent += 1
        if sent % BURST == 0:
            assert time.monotonic() < end, f"only {sent} sent in {SEND_CAP_S} s"
            time.sleep(0.005)  # let the vehicle drain its sockets
    return sent


def test_fuzzed_sitl_survives_keeps_flying_and_answers() -> None:
    rng = random.Random(20240611)
    enc = M.MAVLink(None, 255, 190)
    checker = M.MAVLink(None)
    checker.robust_parsing = True
    with sitl() as s:
        ports = (s.gcs_local, s.api_local)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        valid_frames = 0

        def valid() -> bytes:
            nonlocal valid_frames
            batch = rng.sample(_valid_messages(rng, s.sysid), rng.randrange(1, 4))
            frames = [bytes(m.pack(enc)) for m in batch]
            enc.seq = (enc.seq + 1) % 256
            valid_frames += len(frames)
            return b"".join(frames)

        try:
            samples = [valid() for _ in range(500)]  # frames to mutate
            valid_frames = 0
            drops0 = _kernel_drops(ports)
            assert _send(sock, (_malformed(rng, samples, checker) for _ in range(MALFORMED)),
                         ports, rng) == MALFORMED
            lost_malformed = _kernel_drops(ports) - drops0
            assert _send(sock, (valid() for _ in range(VALID)), ports, rng) == VALID
            lost_valid = _kernel_drops(ports) - drops0 - lost_malformed
        finally:
            sock.close()
        print(f"fuzz: {MALFORMED} malformed datagrams ({lost_malformed} dropped by the kernel), "
              f"{VALID} valid ones with {valid_frames} frames ({lost_valid} dropped): "
              f"{MALFORMED / (MALFORMED + VALID):.0%} malformed")
        assert s.process.poll() is None, s.output()
        # still answers, and its clock still runs
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{s.gcs_local}", source_system=250,
                                          source_component=190, dialect="common")
        try:
            t_boot = []
            param = ack = None
            end = time.monotonic() + 60.0
            while time.monotonic() < end and (param is None or ack is None or len(t_boot) < 2):
                conn.mav.param_request_read_send(s.sysid, 1, b"MIS_TAKEOFF_ALT", -1)
                conn.mav.command_long_send(s.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                           M.MAVLINK_MSG_ID_SYSTEM_TIME, 0, 0, 0, 0, 0, 0)
                for _ in range(200):
                    m = conn.recv_match(blocking=True, timeout=0.1)
                    if m is None:
                        break
                    if m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT":
                        param = m
                    elif m.get_type() == "COMMAND_ACK" and m.command == \
                            M.MAV_CMD_REQUEST_MESSAGE:
                        ack = m
                    elif m.get_type() == "SYSTEM_TIME":
                        t_boot.append(m.time_boot_ms)
                time.sleep(0.2)
            assert param is not None and ack is not None and ack.result == 0
            assert len(t_boot) >= 2 and t_boot[-1] > t_boot[0]
        finally:
            conn.close()
        code = s.stop()
    out = s.output()
    assert code == 0, out
    assert "Traceback" not in out, out
    m = re.search(r"MAVLink in (\d+) messages, dropped (\d+),.* (\d+) over the flood budget",
                  out)
    assert m is not None
    received, dropped, over = int(m.group(1)), int(m.group(2)), int(m.group(3))
    # every malformed datagram that reached the vehicle is dropped and counted (once per run
    # of bad bytes; a changed frame can hold a second bad header), every valid frame is a
    # message or counted over the flood budget (the answers afterwards add a few)
    assert dropped + over >= MALFORMED - lost_malformed, (dropped, over, lost_malformed)
    assert received + over >= valid_frames - 3 * lost_valid, (received, over, valid_frames,
                                                              lost_valid)
