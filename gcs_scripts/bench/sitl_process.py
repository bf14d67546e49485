"""The SITL section of ``morphquad bench``: the real ``morphquad sitl`` process, flown over
MAVLink by a client like the ones people use.

- ``--speed 1``: how far simulated time lags wall time (p50, p99, max), overruns per minute
  and the share of a core the process uses, with both telemetry profiles on and a client
  streaming offboard setpoints at 20 Hz (target: at most 30 % of a core);
- ``--speed max``: the real-time factor with MAVLink on, hovering after a takeoff, by wall
  time and by the process's CPU time (target: at least 100x), with a Zenoh subscriber on every
  topic too;
- in process: the cost per tick of the MAVLink component with both profiles.

Both runs fly the paper world, whatever the SITL's default world is (``run_sitl``; the rows
say so).

Each run is made without and with the Zenoh state bus (the product's default). The lag and the
overruns are the process's own pacer statistics (printed when it stops); the CPU share is read
from /proc over the steady part of the run.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from gcs_scripts.bench import Row
from gcs_scripts.fleet.spawn import Sitl
from gcs_scripts.link import GCS_COMPONENT
from gcs_scripts.link.ports import free_port
from sitl.worlds import PAPER


@dataclass
class RunResult:
    sim_s: float
    wall_s: float
    rtf: float
    lag_p50_us: float
    lag_p99_us: float
    lag_max_us: float
    overruns: int
    cpu_share: float  #: of one core, over the steady part (NaN if not measured)
    flew: bool  #: the vehicle took off during the run
    telemetry_msgs: int  #: datagrams of telemetry the client received
    cpu_s: float  #: CPU time of the SITL process while its loop ran (all its threads)
    samples: int  #: bytes of Zenoh samples a subscriber received (0: none subscribed)

    @property
    def cpu_rtf(self) -> float:
        """Simulated time per CPU second of the SITL: the real-time factor it would reach on a
        core of its own (this machine is shared, so wall time also counts the others)."""
        return self.sim_s / self.cpu_s if self.cpu_s > 0 else math.nan


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _Client:
    """A ground station and an API client: both telemetry ports are drained; on the API link
    it takes off and then (``offboard``) streams setpoints at 20 Hz on a slow circle.

    ``parse`` decodes every message with pymavlink (a realistic script); without it the
    telemetry is only read off the sockets, so that at --speed max the client's own Python
    does not compete with the vehicle for the two cores these machines have."""

    def __init__(self, gcs: int, api: int, parse: bool) -> None:
        from pymavlink.dialects.v20 import common

        self.dialect = common
        self.enc = common.MAVLink(None, 245, GCS_COMPONENT)
        self.parser = common.MAVLink(None)
        self.parser.robust_parsing = True
        self.parse = parse
        self.socks = []
        for port in (gcs, api):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", port))
            s.settimeout(0.005)
            self.socks.append(s)
        self.vehicle: tuple[str, int] | None = None
        self.sysid = 1
        self.flying = False  #: seen armed and above 1.5 m (the run measured a flight)
        self.count = 0
        self.datagrams = 0
        self.stop = threading.Event()

    def _send(self, msg) -> None:
        if self.vehicle is not None:
            self.socks[1].sendto(bytes(msg.pack(self.enc)), self.vehicle)
            self.enc.seq = (self.enc.seq + 1) % 256

    def _read(self) -> None:
        for s in self.socks:
            while True:
                try:
                    data, addr = s.recvfrom(65536)
                except (TimeoutError, BlockingIOError):
                    break
                self.datagrams += 1
                if s is self.socks[1] and self.vehicle is None and len(data) > 10:
                    self.vehicle = addr
                    self.sysid = data[5]  # the MAVLink 2 header's system id
                if self.parse or not self.flying:
                    msgs = self.parser.parse_buffer(data) or []
                    self.count += len(msgs)
                    for msg in msgs:
                        self.on_message(msg, s is self.socks[1])
                s.settimeout(0.0)
            s.settimeout(0.005)

    def on_message(self, msg, api: bool) -> None:  # noqa: ANN001 (a pymavlink message)
        """A message received (on the API link if ``api``)."""
        if msg.get_type() == "GLOBAL_POSITION_INT" and msg.relative_alt > 1500:
            self.flying = True

    def fly(self, offboard: bool, until: float) -> None:
        m = self.dialect
        while self.vehicle is None and time.monotonic() < until and not self.stop.is_set():
            self._read()
        nan, sysid = math.nan, self.sysid
        t0 = time.monotonic()
        next_sp = next_hb = next_arm = t0
        in_offboard = False
        while time.monotonic() < until and not self.stop.is_set():
            now = time.monotonic()
            if not self.flying and now >= next_arm:
                # again every second until it flies: on its EKF the vehicle refuses arming
                # until the filter has converged
                next_arm += 1.0
                self._send(m.MAVLink_command_long_message(
                    sysid, 1, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, nan, nan, nan, 2.0))
                self._send(m.MAVLink_command_long_message(
                    sysid, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
            if now >= next_hb:
                next_hb += 1.0
                self._send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID,
                                                       0, 0, 0, 3))
            if offboard and now >= next_sp:
                next_sp += 0.05  # 20 Hz, as MAVSDK streams
                a = 2 * math.pi * (now - t0) / 20.0
                self._send(m.MAVLink_set_position_target_local_ned_message(
                    0, sysid, 1, m.MAV_FRAME_LOCAL_NED, 2552, math.cos(a) - 1.0, math.sin(a), -2.0,
                    0, 0, 0, 0, 0, 0, 0.0, 0))
                if not in_offboard and now - t0 > 5.0:
                    in_offboard = True
                    self._send(m.MAVLink_command_long_message(
                        sysid, 1, m.MAV_CMD_DO_SET_MODE, 0, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6,
                        0, 0, 0, 0, 0))
            self._read()

    def close(self) -> None:
        self.stop.set()
        for s in self.socks:
            s.close()


def run_summary(sitl: Sitl) -> dict:
    """The summary a stopped SITL wrote into its status file (RuntimeError if none)."""
    summary = (sitl.status or {}).get("summary")
    if summary is None:
        raise RuntimeError(f"morphquad sitl did not report its run:\n{sitl.output()}")
    return summary


class _Subscriber:
    """A Zenoh session in this process subscribed to every topic of the vehicle, counting
    the bytes of the samples it gets (as a capture would receive them)."""

    def __init__(self, endpoint: str, sysid: int) -> None:
        from gcs_scripts.link.zenoh_config import ClientOptions, open_session

        self.bytes = 0
        self.session = open_session(ClientOptions(connect=(endpoint,)))
        self.sub = self.session.declare_subscriber(f"morphquad/{sysid}/**", self._count)

    def _count(self, sample) -> None:  # noqa: ANN001 (a zenoh Sample)
        self.bytes += len(sample.payload.to_bytes())

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def run_sitl(speed: str, duration_s: float, zenoh: bool, offboard: bool = True,
             instance: int = 90, extra: Sequence[str] = (), subscribe: bool = False) -> RunResult:
    """One ``morphquad sitl`` run of ``duration_s`` simulated seconds, flown by the client,
    in the paper world unless ``extra`` (more arguments of the SITL) names another;
    ``subscribe``: a subscriber on every Zenoh topic, so that every sample is built and
    published. The figures are the ones its status file gives when it stops."""
    gcs, api = free_port(), free_port()
    zenoh_at = f"tcp/127.0.0.1:{free_port(tcp=True)}"
    args = ["--instance", str(instance), "--speed", speed, "--duration", str(duration_s),
            "--gcs", f"127.0.0.1:{gcs}", "--api", f"127.0.0.1:{api}", "--gcs-local", "0",
            "--api-local", "0", "--world", PAPER, *extra]  # the last --world wins
    if zenoh:
        args += ["--zenoh-listen", zenoh_at]
    else:
        args.append("--no-zenoh")
    client = _Client(gcs, api, parse=speed != "max")
    sitl = Sitl(args, keep_lines=200)
    cpu = math.nan
    flyer: threading.Thread | None = None
    subscriber: _Subscriber | None = None
    try:
        sitl.wait_ready(120)
        status = sitl.status or {}
        if zenoh and subscribe:
            subscriber = _Subscriber(zenoh_at, int(status.get("sysid", 1)))
        speed_f = None if speed == "max" else float(speed)
        wall_expected = duration_s / speed_f if speed_f else duration_s / 20.0
        flyer = threading.Thread(target=client.fly, args=(offboard, time.monotonic() +
                                                          wall_expected + 60), daemon=True)
        flyer.start()
        if speed_f is not None and wall_expected > 8:
            time.sleep(3.0)  # past the takeoff
            c0, w0 = _cpu_seconds(sitl.pid), time.monotonic()
            time.sleep(max(1.0, wall_expected - 6.0))
            if sitl.process.poll() is None:
                cpu = (_cpu_seconds(sitl.pid) - c0) / (time.monotonic() - w0)
        sitl.process.wait(timeout=wall_expected * 5 + 120)
    finally:
        client.stop.set()
        if flyer is not None:
            flyer.join(timeout=5)
        client.close()
        sitl.stop(signal.SIGTERM, 20.0)
        if subscriber is not None:
            subscriber.close()
    summary = run_summary(sitl)
    return RunResult(summary["sim_s"], summary["wall_s"], summary["real_time_factor"],
                     summary["lag_p50_us"], summary["lag_p99_us"], summary["lag_max_us"],
                     summary["overruns"], cpu, client.flying, client.datagrams,
                     summary.get("cpu_s", 0.0), subscriber.bytes if subscriber else 0)


def mavlink_us_per_tick(ticks: int = 20000) -> float:
    """In process: the MAVLink component's cost per tick (both profiles, no sockets), flying."""
    import numpy as np

    from autopilot.mavlink.link import API_PROFILE, GCS_PROFILE
    from sitl.build import mavlink_vehicle

    sim = mavlink_vehicle()
    commander, vehicle, loop = sim.commander, sim.mavlink, sim.loop
    assert commander is not None and vehicle is not None
    for profile in (GCS_PROFILE, API_PROFILE):
        vehicle.add_link(profile, profile, lambda _data: None)
    loop.run_until(100_000)
    commander.takeoff(loop.t_us, None)
    commander.arm(loop.t_us)
    loop.run_until(5_000_000)
    t = loop.t_us
    samples = []
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(ticks):
            t += 1000
            vehicle.tick(t)
        samples.append((time.perf_counter() - t0) / ticks * 1e6)
    return float(np.median(samples))


def sitl_benchmarks(quick: bool = False, figures: dict | None = None) -> list[Row]:
    """Rows (figure, value, note) of the SITL section; fills ``figures`` (numbers for --json):
    sitl_lag_p50_us / _p99_us / _max_us, sitl_overruns_per_min, sitl_cpu_share,
    sitl_realtime_factor_max (each also with a _zenoh suffix; the --speed max ones also with
    _cpu, by CPU time, and _zenoh_subscribed), sitl_mavlink_us_per_tick."""
    figures = {} if figures is None else figures
    rows: list[Row] = []
    us = mavlink_us_per_tick(5000 if quick else 20000)
    figures["sitl_mavlink_us_per_tick"] = us
    rows.append(("MAVLink component per tick, both profiles (in process)", f"{us:.2f} us",
                 "telemetry building, packing, batching; no sockets"))
    paced_s = 15.0 if quick else 45.0
    max_s = 60.0 if quick else 120.0
    for zenoh in (False, True):
        tag = "_zenoh" if zenoh else ""
        bus = "Zenoh bus on" if zenoh else "no Zenoh"
        r = run_sitl("1", paced_s, zenoh)
        per_min = r.overruns / (r.wall_s / 60.0) if r.wall_s > 0 else math.nan
        figures.update({f"sitl_lag_p50_us{tag}": r.lag_p50_us,
                        f"sitl_lag_p99_us{tag}": r.lag_p99_us,
                        f"sitl_lag_max_us{tag}": r.lag_max_us,
                        f"sitl_overruns_per_min{tag}": per_min,
                        f"sitl_cpu_share{tag}": r.cpu_share})
        note = (f"--speed 1, {r.sim_s:.0f} s, paper world, gcs+api telemetry, offboard "
                f"setpoints at 20 Hz, {bus}")
        rows.append((f"sitl lag behind wall time p50 / p99 / max ({bus})",
                     f"{r.lag_p50_us:.0f} / {r.lag_p99_us:.0f} / {r.lag_max_us:.0f} us", note))
        rows.append((f"sitl overruns ({bus})", f"{per_min:.2f} /min",
                     f"{r.overruns} in {r.wall_s:.0f} s (catch-up bound 20 ms)"))
        rows.append((f"sitl CPU share ({bus})", f"{100 * r.cpu_share:.0f} % of a core",
                     "target <= 30 %; sleep-then-spin pacing"))
        for subscribe in (False, True) if zenoh else (False,):
            r = run_sitl("max", max_s, zenoh, offboard=False, subscribe=subscribe)
            if not r.flew:
                raise RuntimeError("the --speed max run did not take off: its figure would "
                                   "not be a flight's")
            which = f"paper world, {bus}" + (", a subscriber on every topic" if subscribe
                                              else "")
            key = f"sitl_realtime_factor_max{tag}{'_subscribed' if subscribe else ''}"
            figures[key], figures[f"{key}_cpu"] = r.rtf, r.cpu_rtf
            got = f", {r.samples / 1e6:.0f} MB of samples received" if subscribe else ""
            rows.append((f"sitl --speed max real-time factor ({which})",
                         f"{r.rtf:.0f}x wall / {r.cpu_rtf:.0f}x CPU",
                         f"target >= 100x; {r.sim_s:.0f} s simulated in {r.wall_s:.1f} s wall, "
                         f"{r.cpu_s:.1f} s CPU, takeoff and hover, both profiles to a client "
                         f"({r.telemetry_msgs} datagrams{got})"))
    r = run_sitl("1", paced_s, False, extra=["--params", str(sensors_params_file())])
    figures["sitl_cpu_share_sensors"] = r.cpu_share
    rows.append(("sitl CPU share, all six sensor models on (no Zenoh)",
                 f"{100 * r.cpu_share:.0f} % of a core",
                 f"--speed 1, {r.sim_s:.0f} s, as the paper world's run above; target <= 30 %"))
    r = run_sitl("1", paced_s, True, extra=REALISTIC_ARGS)
    figures["sitl_cpu_share_realistic_zenoh"] = r.cpu_share
    rows.append(("sitl CPU share, realistic world (Zenoh bus on)",
                 f"{100 * r.cpu_share:.0f} % of a core",
                 f"--speed 1, {r.sim_s:.0f} s, {' '.join(REALISTIC_ARGS)}, as above"
                 f"{'' if r.flew else ', DID NOT TAKE OFF'}; target <= 30 %"))
    return rows


#: The SITL's arguments of the realistic world as it flies: its preset and the robust gains.
REALISTIC_ARGS = ("--world", "realistic", "--gains", "robust")


def sensors_params_file() -> Path:
    """A --params file that turns every sensor model of the realistic world on."""
    import tempfile

    from gcs_scripts.bench.offline import SENSOR_MODELS

    path = Path(tempfile.mkdtemp(prefix="morphquad-bench-")) / "sensors.toml"
    path.write_text("".join(f"[sensors.{n}]\nenabled = true\n" for n in SENSOR_MODELS))
    return path


if __name__ == "__main__":
    for row in sitl_benchmarks(quick="--quick" in sys.argv):
        print(" | ".join(row))
