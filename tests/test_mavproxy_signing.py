"""A signed MAVProxy session, as docs/guides/signing.md tells it: ``signing setup PASSPHRASE``
gives the vehicle its key over loopback; signed, MAVProxy takes off, folds and lands; with its
signing turned off, the same commands are refused (no COMMAND_ACK, the vehicle does not move,
its STATUSTEXT counts them); ``signing key PASSPHRASE`` and it flies again."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import pytest
from _mavproxy import Mavproxy
from _sitl_process import sitl

pytestmark = pytest.mark.slow  # a vehicle process and MAVProxy

PASSPHRASE = "morphquad-signed-session"


def _arm_when_ready(mp: Mavproxy, timeout_s: float = 60.0) -> None:
    """``arm throttle`` again a moment after each refusal, as the MAVProxy guide tells a user
    to: in its first seconds the realistic world's EKF has not converged ("Arming denied: ekf
    not converged")."""
    answers = ("COMPONENT_ARM_DISARM: ACCEPTED", "COMPONENT_ARM_DISARM: DENIED",
               "COMPONENT_ARM_DISARM: TEMPORARILY_REJECTED")
    end = time.monotonic() + timeout_s
    while True:
        start = mp.command("arm throttle")
        mp.wait_for(lambda line: any(a in line for a in answers), start)
        if answers[0] in mp.since(start):
            return
        assert time.monotonic() < end, "arming still refused:\n" + mp.since(start)
        time.sleep(1.0)


def test_mavproxy_signed_session_flies_and_unsigned_is_refused(tmp_path: Path) -> None:
    state = tmp_path / "state"
    with sitl("--state-dir", str(state), speed="1") as s:
        mp = Mavproxy(f"udpin:127.0.0.1:{s.gcs}", tmp_path)
        try:
            mp.connected()
            mp.command(f"signing setup {PASSPHRASE}", "AP: Signing key set")
            mp.command("long DO_SET_MODE 1 4 2", "Got COMMAND_ACK: DO_SET_MODE: ACCEPTED")
            _arm_when_ready(mp)
            mp.wait_for("AP: Takeoff complete", start=0)
            mp.command("long MAV_CMD_USER_1 4", "AP: fold to H done",
                       "Got COMMAND_ACK: USER_1: ACCEPTED")
            # MAVProxy's own signing off: what it sends is unsigned from now on
            mp.command("signing disable")
            time.sleep(1.5)  # the vehicle's refusal report is at most once a second
            start = mp.command("long MAV_CMD_USER_1 1", "AP: Signing refused gcs: unsigned")
            mp.command("long DO_SET_MODE 1 4 6")
            time.sleep(3.0)
            answer = mp.since(start)
            assert "COMMAND_ACK" not in answer and "fold to X" not in answer, answer
            assert "Mode: Land" not in answer, answer
            mp.command("status NAMED_VALUE_FLOAT", "FOLD_CFG, value : 4.0")
            # signed again: it folds back and lands
            mp.command(f"signing key {PASSPHRASE}")
            mp.command("long MAV_CMD_USER_1 1", "AP: fold to X done")
            mp.command("long DO_SET_MODE 1 4 6", "Got COMMAND_ACK: DO_SET_MODE: ACCEPTED")
        finally:
            mp.stop()
    refused = s.vehicle.status["summary"]["mavlink_rx_refused"]
    assert refused.get("unsigned", 0) >= 2 and set(refused) == {"unsigned"}, refused
    key_file = state / "mavlink-signing-key.bin"
    assert key_file.read_bytes()[:32] == hashlib.sha256(PASSPHRASE.encode()).digest()
