"""The flood section of ``morphquad bench``: a hovering ``--speed 1`` vehicle (the real
``morphquad sitl`` process, loopback only) flooded on its ground-station link while a
legitimate client on its API link keeps asking it for a message.

The flooder sends one MAVLink frame per datagram at a fixed rate for a fixed time (bounded in
count and time), from its own socket. The legitimate client sends a REQUEST_MESSAGE every
100 ms and counts the COMMAND_ACKs that come back. The figures: the vehicle's simulated over
wall time during the flood (from the telemetry's ``time_boot_ms``), its lag p99 and overruns
over the whole run (its own pacer statistics, printed when it stops), what it counted as
dropped by its flood budgets, and the share of the legitimate requests answered.
"""

from __future__ import annotations

import math
import signal
import socket
import threading
import time
from dataclasses import dataclass

from gcs_scripts.bench import Row
from gcs_scripts.bench.sitl_process import _Client, run_summary
from gcs_scripts.fleet.spawn import Sitl
from gcs_scripts.link import GCS_COMPONENT
from gcs_scripts.link.ports import free_port

#: Messages a flood is made of, by name: what each datagram holds.
FLOOD_KINDS = ("REQUEST_MESSAGE", "PARAM_REQUEST_LIST", "COMMAND_LONG")


@dataclass
class FloodResult:
    kind: str
    rate: int  #: datagrams per second sent
    sent: int  #: datagrams the flooder sent
    sim_over_wall: float  #: simulated / wall time during the flood (telemetry clock)
    lag_p99_us: float  #: whole run, the vehicle's pacer
    overruns: int
    ticks_lost: int
    dropped: int  #: MAVLink input the vehicle counted as dropped by its budgets
    legit_sent: int  #: requests of the legitimate client during the flood
    legit_answered: int  #: ... answered with a COMMAND_ACK


def _flood_frame(kind: str, sysid: int) -> bytes:
    from pymavlink.dialects.v20 import common as m

    enc = m.MAVLink(None, 250, GCS_COMPONENT)
    if kind == "REQUEST_MESSAGE":
        msg = m.MAVLink_command_long_message(sysid, 1, m.MAV_CMD_REQUEST_MESSAGE, 0,
                                             m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0, 0, 0, 0,
                                             0, 0)
    elif kind == "PARAM_REQUEST_LIST":
        msg = m.MAVLink_param_request_list_message(sysid, 1)
    elif kind == "COMMAND_LONG":  # an unsupported command: ACKed UNSUPPORTED
        msg = m.MAVLink_command_long_message(sysid, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
    else:
        raise ValueError(f"unknown flood kind {kind!r} (choose from {', '.join(FLOOD_KINDS)})")
    return bytes(msg.pack(enc))


def flood(target: tuple[str, int], frame: bytes, rate: int, seconds: float,
          stop: threading.Event) -> int:
    """Send ``frame`` to ``target`` ``rate`` times a second for ``seconds`` (bounded: at most
    rate * seconds datagrams); returns how many were sent."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    total = int(rate * seconds)
    sent = 0
    t0 = time.perf_counter()
    try:
        while not stop.is_set():
            elapsed = time.perf_counter() - t0
            if elapsed >= seconds:
                break
            due = min(total, int(elapsed * rate) + 1)
            while sent < due:
                try:
                    s.sendto(frame, target)
                except OSError:
                    pass  # ICMP refused or buffer full: a flooder does not care
                sent += 1
            time.sleep(0.0005)
    finally:
        s.close()
    return sent


class _Legit(_Client):
    """The bench's flying client (takeoff, hover, GCS heartbeat) that also sends a
    REQUEST_MESSAGE every 100 ms on the API link while ``asking`` and counts the ACKs; and
    reads the telemetry clock. It decodes everything it receives."""

    def __init__(self, gcs: int, api: int) -> None:
        super().__init__(gcs, api, parse=True)
        self.asking = threading.Event()
        self.asked = 0
        self.answered = 0
        self.boot_ms = 0  #: time_boot_ms of the last GLOBAL_POSITION_INT received

    def on_message(self, msg, api: bool) -> None:  # noqa: ANN001 (a pymavlink message)
        name = msg.get_type()
        if name == "GLOBAL_POSITION_INT":
            self.boot_ms = msg.time_boot_ms
            if msg.relative_alt > 1500:
                self.flying = True
        elif (name == "COMMAND_ACK" and api and msg.command == self.dialect.MAV_CMD_REQUEST_MESSAGE
              and msg.target_system == 245):
            self.answered += 1

    def ask_loop(self) -> None:
        m = self.dialect
        while not self.stop.is_set():
            if self.asking.is_set() and self.vehicle is not None:
                self._send(m.MAVLink_command_long_message(
                    self.sysid, 1, m.MAV_CMD_REQUEST_MESSAGE, 0,
                    m.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
                self.asked += 1
            time.sleep(0.1)


def run_flood(kind: str = "REQUEST_MESSAGE", rate: int = 20_000, flood_s: float = 5.0,
              instance: int = 91) -> FloodResult:
    """One hovering ``--speed 1`` run flooded for ``flood_s`` on its ground-station link."""
    gcs, api = free_port(), free_port()
    duration = 8.0 + flood_s + 2.0
    args = ["--instance", str(instance), "--speed", "1", "--duration", str(duration),
            "--gcs", f"127.0.0.1:{gcs}", "--api", f"127.0.0.1:{api}", "--gcs-local", "0",
            "--api-local", "0", "--no-zenoh"]
    client = _Legit(gcs, api)
    sitl = Sitl(args, keep_lines=200)
    stop = threading.Event()
    threads: list[threading.Thread] = []
    sent = 0
    try:
        sitl.wait_ready(120)
        target = ("127.0.0.1", sitl.local_port("gcs") or 0)
        frame = _flood_frame(kind, sitl.sysid)
        flyer = threading.Thread(target=client.fly, args=(False, time.monotonic() + duration + 30),
                                 daemon=True)
        asker = threading.Thread(target=client.ask_loop, daemon=True)
        threads = [flyer, asker]
        for t in threads:
            t.start()
        t_end = time.monotonic() + 20.0
        while not client.flying and time.monotonic() < t_end:
            time.sleep(0.05)
        while time.monotonic() < t_end and client.boot_ms < 7500:  # steady hover first
            time.sleep(0.05)
        boot0, wall0 = client.boot_ms, time.monotonic()
        client.asking.set()
        asked0, answered0 = client.asked, client.answered
        sent = flood(target, frame, rate, flood_s, stop)
        time.sleep(0.3)  # the last answers
        client.asking.clear()
        boot1, wall1 = client.boot_ms, time.monotonic()
        legit_sent, legit_answered = client.asked - asked0, client.answered - answered0
        sitl.process.wait(timeout=duration * 3 + 60)
    finally:
        stop.set()
        client.stop.set()
        for t in threads:
            t.join(timeout=5)
        client.close()
        sitl.stop(signal.SIGTERM, 20.0)
    summary = run_summary(sitl)
    ratio = (boot1 - boot0) / 1000.0 / (wall1 - wall0) if wall1 > wall0 else math.nan
    return FloodResult(kind, rate, sent, ratio, summary["lag_p99_us"], summary["overruns"],
                       summary["ticks_lost"], int(summary.get("mavlink_rx_over_budget", 0)),
                       legit_sent, legit_answered)


def flood_benchmarks(quick: bool = False, figures: dict | None = None) -> list[Row]:
    """Rows of the flood section; fills ``figures``: flood_<kind>_sim_over_wall,
    _lag_p99_us, _overruns, _dropped, _legit_answered (share)."""
    figures = {} if figures is None else figures
    rows: list[Row] = []
    kinds = ("REQUEST_MESSAGE",) if quick else FLOOD_KINDS
    for kind in kinds:
        r = run_flood(kind)
        key = f"flood_{kind.lower()}"
        share = r.legit_answered / r.legit_sent if r.legit_sent else math.nan
        figures.update({f"{key}_sim_over_wall": r.sim_over_wall,
                        f"{key}_lag_p99_us": r.lag_p99_us, f"{key}_overruns": r.overruns,
                        f"{key}_dropped": r.dropped, f"{key}_legit_answered": share})
        rows.append((f"{kind} flood {r.rate}/s for 5 s: sim / wall time", f"{r.sim_over_wall:.2f}",
                     f"{r.sent} datagrams to the gcs link of a --speed 1 hover"))
        rows.append((f"{kind} flood: lag p99, overruns (whole run)",
                     f"{r.lag_p99_us:.0f} us, {r.overruns}",
                     f"{r.ticks_lost} ticks lost; target p99 < 2000 us, 0 overruns"))
        rows.append((f"{kind} flood: dropped by the budgets / legit answered",
                     f"{r.dropped} / {r.legit_answered} of {r.legit_sent}",
                     "a REQUEST_MESSAGE every 100 ms on the api link"))
    return rows
