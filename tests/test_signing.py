"""MAVLink 2 signing of ``morphquad sitl``, over real UDP on loopback: a client of raw UDP
sockets and pymavlink's encoder (its MAVLinkSigning fields set by hand, so that each frame's
link id and timestamp are the test's choice) plays the ground station; signatures are
checked here with hashlib, not with the product's code."""

from __future__ import annotations

import hashlib
import os
import socket
import stat
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from _sitl_process import TestSitl as RunningSitl
from _sitl_process import sitl
from pymavlink.dialects.v20 import development as mavlink

KEY = hashlib.sha256(b"morphquad test passphrase").digest()
OTHER_KEY = hashlib.sha256(b"not the key").digest()
EPOCH_2015 = 1420070400
MINUTE = 6_000_000  # in 10 us units
REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE


def now_ts() -> int:
    return int((time.time() - EPOCH_2015) * 100_000)


class Client:
    """A ground station on a UDP socket of its own, writing to the vehicle's port."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.vehicle = ("127.0.0.1", port)
        self.enc = mavlink.MAVLink(None, sysid, compid)
        self.dec = mavlink.MAVLink(None)  # no key: it decodes signed frames without a check
        self.dec.robust_parsing = True
        self.raw: list[bytes] = []
        self.texts: list[str] = []  #: every STATUSTEXT received

    def frame(self, msg: mavlink.MAVLink_message, key: bytes | None = None,
              ts: int | None = None, link_id: int = 0) -> bytes:
        s = self.enc.signing
        s.secret_key, s.sign_outgoing = key, key is not None
        s.link_id, s.timestamp = link_id, now_ts() if ts is None else ts
        self.enc.seq = (self.enc.seq + 1) & 0xFF
        return msg.pack(self.enc)

    def send(self, frame: bytes) -> None:
        self.sock.sendto(frame, self.vehicle)

    def receive(self, seconds: float) -> list:
        out, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            self.raw.append(data)
            out.extend(self.dec.parse_buffer(data) or [])
        self.texts += [m.text for m in out if m.get_type() == "STATUSTEXT"]
        return out

    def wait(self, match: Callable[[object], bool], seconds: float):  # noqa: ANN201
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for m in self.receive(0.1):
                if match(m):
                    return m
        return None

    def ack(self, frame: bytes, command: int = REQUEST_MESSAGE, seconds: float = 3.0):  # noqa: ANN201
        self.receive(0.05)  # drop what came before
        self.send(frame)
        return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                         seconds)

    def text(self, part: str, seconds: float = 3.0) -> bool:
        """Whether a STATUSTEXT containing ``part`` came (or comes within ``seconds``)."""
        return any(part in t for t in self.texts) or self.wait(
            lambda m: m.get_type() == "STATUSTEXT" and part in m.text, seconds) is not None

    def hello(self) -> None:
        """An unsigned GCS heartbeat (always accepted): the vehicle then sends to us."""
        self.send(self.frame(self.enc.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                      mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)))
        assert self.wait(lambda m: m.get_type() == "HEARTBEAT", 5.0) is not None

    def ready(self, seconds: float = 30.0) -> bool:
        """Whether the vehicle says it may be armed (SYS_STATUS's pre-arm check healthy: its
        estimator converged), within ``seconds``, as a ground station waits for it."""
        ok = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        return self.wait(lambda m: m.get_type() == "SYS_STATUS"
                         and m.onboard_control_sensors_health & ok, seconds) is not None

    def request(self, sysid: int, **signed: object) -> bytes:
        msg = self.enc.command_long_encode(sysid, 1, REQUEST_MESSAGE, 0,
                                           mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                           0, 0, 0, 0, 0, 0)
        return self.frame(msg, **signed)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "key.bin"
    path.write_bytes(KEY)
    return path


def _signed_args(tmp_path: Path, key_file: Path, *extra: str) -> list[str]:
    return ["--signing-key", str(key_file), "--state-dir", str(tmp_path / "state"), *extra]


@contextmanager
def _session(*sitl_args: str, hello: bool = True) -> Iterator[tuple[RunningSitl, Client]]:
    """A vehicle at --speed 1 and a client on its ground-station port (which said hello)."""
    with sitl(*sitl_args, speed="1") as s:
        c = Client(s.gcs_local)
        try:
            if hello:
                c.hello()
            yield s, c
        finally:
            c.close()


def _refused(s: RunningSitl) -> dict:
    """What signing refused, by reason, from the stop summary."""
    return s.vehicle.status["summary"]["mavlink_rx_refused"]


@pytest.mark.slow
def test_wrong_key_is_refused_counted_and_cannot_lock_out_the_real_sender(
        tmp_path: Path, key_file: Path) -> None:
    with _session(*_signed_args(tmp_path, key_file)) as (s, c):
        assert c.ack(c.request(s.sysid, key=KEY, link_id=3)) is not None
        # a forged frame of the same stream, timestamp ten minutes ahead: pymavlink's
        # check_signature would store that timestamp before comparing the signature
        forged = c.request(s.sysid, key=OTHER_KEY, link_id=3, ts=now_ts() + 10 * MINUTE)
        assert c.ack(forged, seconds=1.5) is None
        assert c.text("Signing refused gcs: bad signature 1")  # reported
        assert c.ack(c.request(s.sysid, key=KEY, link_id=3)) is not None
    assert _refused(s) == {"bad signature": 1}


@pytest.mark.slow
def test_replayed_and_older_frames_are_refused(tmp_path: Path, key_file: Path) -> None:
    with _session(*_signed_args(tmp_path, key_file)) as (s, c):
        t = now_ts()
        first = c.request(s.sysid, key=KEY, ts=t)
        assert c.ack(first) is not None
        assert c.ack(first, seconds=1.5) is None  # the same bytes again: a replay
        assert c.ack(c.request(s.sysid, key=KEY, ts=t - 100), seconds=1.5) is None
        assert c.ack(c.request(s.sysid, key=KEY, ts=t + 1)) is not None
        # another stream (link id) has a timestamp of its own
        assert c.ack(c.request(s.sysid, key=KEY, ts=t - 100, link_id=9)) is not None
    assert _refused(s) == {"old timestamp": 2}


@pytest.mark.slow
def test_a_new_stream_may_start_at_most_one_minute_behind(tmp_path: Path,
                                                          key_file: Path) -> None:
    with _session(*_signed_args(tmp_path, key_file)) as (s, c):
        assert c.ack(c.request(s.sysid, key=KEY, link_id=1, ts=now_ts() - 2 * MINUTE),
                     seconds=1.5) is None
        assert c.ack(c.request(s.sysid, key=KEY, link_id=2,
                               ts=now_ts() - MINUTE // 2)) is not None
    assert _refused(s) == {"stale new stream": 1}


@pytest.mark.slow
def test_unsigned_frames_never_reach_the_commander_except_the_allow_list(
        tmp_path: Path, key_file: Path) -> None:
    with _session(*_signed_args(tmp_path, key_file)) as (s, c):  # hello: HEARTBEAT, unsigned
        e = c.enc
        for msg in (e.radio_status_encode(200, 200, 100, 0, 0, 0, 0),
                    e.adsb_vehicle_encode(1, 0, 0, 0, 0, 0, 0, 0, b"X", 0, 0, 0, 0),
                    e.collision_encode(0, 1, 0, 0, 0, 0, 0)):
            c.send(c.frame(msg))
        assert c.ack(c.request(s.sysid), seconds=1.5) is None
        arm = e.command_long_encode(s.sysid, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                    1, 0, 0, 0, 0, 0, 0)
        assert c.ack(c.frame(arm), mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.5) is None
        c.send(c.frame(e.param_set_encode(s.sysid, 1, b"MIS_TAKEOFF_ALT", 7.0,
                                          mavlink.MAV_PARAM_TYPE_REAL32)))
        c.send(c.frame(e.param_request_read_encode(s.sysid, 1, b"MIS_TAKEOFF_ALT", -1),
                       key=KEY))
        value = c.wait(lambda m: m.get_type() == "PARAM_VALUE", 3.0)
        assert value is not None and value.param_value == pytest.approx(2.5)
        c.send(c.frame(e.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                          mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)))
        hb = c.wait(lambda m: m.get_type() == "HEARTBEAT", 3.0)
        assert hb is not None and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert _refused(s) == {"unsigned": 3}
    # heartbeats, the three allowed messages and the signed request arrived
    assert s.vehicle.status["summary"]["mavlink_rx_messages"] >= 6


@pytest.mark.slow
def test_with_signing_optional_unsigned_commands_are_answered(tmp_path: Path,
                                                              key_file: Path) -> None:
    optional = _signed_args(tmp_path, key_file, "--set", "MAV_SIGN_CFG=0")
    with _session(*optional, hello=False) as (s, c):
        assert c.ack(c.request(s.sysid)) is not None
        assert c.ack(c.request(s.sysid, key=OTHER_KEY), seconds=1.5) is None
    assert _refused(s) == {"bad signature": 1}


def _frames(datagram: bytes) -> list[bytes]:
    out, i = [], 0
    while i < len(datagram):
        assert datagram[i] == 0xFD, "MAVLink 2 only"
        n = 10 + datagram[i + 1] + 2 + (13 if datagram[i + 2] & 1 else 0)
        out.append(datagram[i : i + n])
        i += n
    return out


@pytest.mark.slow
def test_telemetry_is_signed_with_the_key_and_timestamps_rise(tmp_path: Path,
                                                              key_file: Path) -> None:
    with _session(*_signed_args(tmp_path, key_file)) as (s, c):
        c.receive(1.5)
    frames = [f for d in c.raw for f in _frames(d)]
    assert len(frames) > 50
    last = 0
    for f in frames:
        assert f[2] & 1, "an unsigned frame left the vehicle"
        assert hashlib.sha256(KEY + f[:-6]).digest()[:6] == f[-6:]
        ts = int.from_bytes(f[-12:-6], "little")
        assert ts > last
        last = ts
        assert f[-13] == 0  # link id of the ground-station link
    assert abs(last - now_ts()) < 5 * 100_000  # the clock, in 10 us units since 2015


def _setup_signing(c: Client, sysid: int, new_key: bytes, **signed: object) -> bytes:
    return c.frame(c.enc.setup_signing_encode(sysid, 1, list(new_key), now_ts()), **signed)


@pytest.mark.slow
def test_setup_signing_on_loopback_sets_a_key_that_survives_a_restart(tmp_path: Path) -> None:
    state = tmp_path / "state"
    with _session("--state-dir", str(state)) as (s, c):
        assert c.ack(c.request(s.sysid)) is not None  # no key: unsigned is fine
        c.send(_setup_signing(c, s.sysid, KEY))
        assert c.text("Signing key set")
        assert c.ack(c.request(s.sysid), seconds=1.5) is None
        assert c.ack(c.request(s.sysid, key=KEY)) is not None
    path = state / "mavlink-signing-key.bin"
    data = path.read_bytes()
    assert len(data) == 40 and data[:32] == KEY
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    stored_ts = int.from_bytes(data[32:], "little")
    assert abs(stored_ts - now_ts()) < 60 * 100_000
    with _session("--state-dir", str(state)) as (s, c):
        assert any("MAVLink signing: on" in line for line in s.vehicle.status["banner"])
        assert c.ack(c.request(s.sysid), seconds=1.5) is None
        assert c.ack(c.request(s.sysid, key=KEY)) is not None
        # with a key, SETUP_SIGNING must be signed with it: an unsigned one is refused
        c.send(_setup_signing(c, s.sysid, OTHER_KEY))
        assert c.ack(c.request(s.sysid, key=KEY)) is not None
        # the all-zero key, signed: signing off, the file gone
        c.send(_setup_signing(c, s.sysid, bytes(32), key=KEY))
        assert c.text("Signing disabled")
        assert c.ack(c.request(s.sysid)) is not None
    assert _refused(s) == {"unsigned": 2}
    assert not path.exists()


@pytest.mark.slow
def test_setup_signing_is_refused_while_armed(tmp_path: Path, key_file: Path) -> None:
    with _session(*_signed_args(tmp_path, key_file)) as (s, c):
        e = c.enc
        takeoff = c.frame(e.command_long_encode(s.sysid, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                                1, 4, 2, 0, 0, 0, 0), key=KEY)
        assert c.ack(takeoff, mavlink.MAV_CMD_DO_SET_MODE).result == 0
        assert c.ready()
        arm = c.frame(e.command_long_encode(s.sysid, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                            0, 1, 0, 0, 0, 0, 0, 0), key=KEY)
        assert c.ack(arm, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == 0
        c.send(_setup_signing(c, s.sysid, OTHER_KEY, key=KEY))
        assert c.text("SETUP_SIGNING refused: armed")
        assert c.ack(c.request(s.sysid, key=KEY)) is not None  # the old key still holds
    assert (tmp_path / "state" / "mavlink-signing-key.bin").read_bytes()[:32] == KEY


def test_setup_signing_without_a_key_is_refused_from_another_machine() -> None:
    # every address here is loopback, so the link's notion of its peer is set by hand
    from _mav_harness import Harness

    h = Harness()
    h.link.peer_is_local = False
    msg = h.client.setup_signing_encode(h.sysid, 1, list(KEY), now_ts())
    h.vehicle.receive(h.link, msg.pack(h.client), 0)
    assert h.vehicle.signing.key is None
    texts = [m.text for d in h.out for m in mavlink.MAVLink(None).parse_buffer(d) or []
             if m.get_type() == "STATUSTEXT"]
    assert "SETUP_SIGNING refused: no key, not loopback" in texts
    h.link.peer_is_local = True
    h.vehicle.receive(h.link, msg.pack(h.client), 0)
    assert h.vehicle.signing.key == KEY


def _sitl_refusal(*args: str) -> tuple[int, str]:
    import subprocess
    import sys

    from _sitl_process import ROOT

    r = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "sitl", "--gcs-local", "0",
                        "--api-local", "0", *args], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    return r.returncode, r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("args, named", [
    (["--bind", "0.0.0.0", "--no-zenoh"], "--bind 0.0.0.0"),
    (["--zenoh-listen", "tcp/0.0.0.0:0"], "--zenoh-listen tcp/0.0.0.0:0"),
    (["--bind", "0.0.0.0", "--no-zenoh", "--signing-key", "KEY", "--set", "MAV_SIGN_CFG=0"],
     "--bind 0.0.0.0"),
])
def test_opening_the_ports_beyond_loopback_without_signing_is_refused(
        args: list[str], named: str, key_file: Path, tmp_path: Path) -> None:
    args = [str(key_file) if a == "KEY" else a for a in args]
    code, err = _sitl_refusal(*args, "--state-dir", str(tmp_path / "state"))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0] == (f"morphquad sitl: {named} would let other machines fly the vehicle "
                        "without MAVLink signing; give --signing-key FILE (signing is then "
                        "required) or --insecure")


def test_exposure_rule() -> None:
    from sitl.exposure import exposure_refusal

    assert exposure_refusal("127.0.0.1", ("tcp/127.0.0.1:7447", "tcp/[::1]:7447"), False,
                            False) is None
    assert exposure_refusal("localhost", (), False, False) is None
    assert exposure_refusal("0.0.0.0", (), False, False) is not None
    assert exposure_refusal("192.168.1.10", (), False, False) is not None
    assert exposure_refusal("0.0.0.0", ("tcp/0.0.0.0:7447",), True, False) is None
    assert exposure_refusal("0.0.0.0", ("tcp/0.0.0.0:7447",), False, True) is None


@pytest.mark.slow
def test_a_bad_key_file_is_one_clear_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.key"
    bad.write_bytes(b"short")
    code, err = _sitl_refusal("--signing-key", str(bad), "--state-dir", str(tmp_path / "s"))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "not a signing key" in err


def test_pymavlinks_own_check_is_locked_out_by_one_forged_frame() -> None:
    """The deviation the vehicle does not inherit: pymavlink 2.4.50's ``check_signature``
    stores the stream's timestamp before comparing the signature."""
    sender = mavlink.MAVLink(None, 1, 1)
    receiver = mavlink.MAVLink(None)
    receiver.signing.secret_key = KEY
    hb = sender.heartbeat_encode(2, 12, 0, 0, 0)

    def signed(key: bytes, ts: int) -> bytearray:
        sender.signing.secret_key, sender.signing.sign_outgoing = key, True
        sender.signing.timestamp = ts
        return bytearray(hb.pack(sender))

    t = now_ts()
    with pytest.raises(mavlink.MAVError):
        receiver.decode(signed(OTHER_KEY, t + 10 * MINUTE))
    with pytest.raises(mavlink.MAVError):  # the genuine frame, refused as "old timestamp"
        receiver.decode(signed(KEY, t))


def test_swarm_hands_the_key_and_insecure_to_every_vehicle(key_file: Path) -> None:
    import argparse

    from gcs_scripts.fleet import swarm as swarm_module
    from sitl.process import add_arguments

    parser = argparse.ArgumentParser()
    swarm_module.add_arguments(parser)
    args = parser.parse_args(["--count", "2", "--bind", "0.0.0.0", "--signing-key",
                              str(key_file), "--insecure"])
    sitl_parser = argparse.ArgumentParser()
    add_arguments(sitl_parser)
    for spec in swarm_module.plan(args):
        child = sitl_parser.parse_args(list(spec.argv))
        assert child.bind == "0.0.0.0" and child.signing_key == key_file and child.insecure
