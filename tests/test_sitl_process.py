"""``morphquad sitl`` as a process: where to connect, system id per instance, clean shutdown
on SIGINT and SIGTERM, refused options, the pacer."""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys

import pytest
from _sitl_process import heartbeat_on, sitl

os.environ["MAVLINK20"] = "1"

from gcs_scripts.fleet.spawn import Sitl, SitlStartError  # noqa: E402
from gcs_scripts.link.ports import free_port, port_is_free  # noqa: E402
from sitl import pacing, process  # noqa: E402


@pytest.mark.slow
def test_prints_where_to_connect_and_uses_instance_ids() -> None:
    with sitl(instance=3) as s:
        hb = heartbeat_on(s.api)
        assert hb is not None and hb.get_srcSystem() == 4 and hb.get_srcComponent() == 1
    out = s.output()
    assert "system id 4" in out
    assert f"MAVLink gcs link: telemetry to udp 127.0.0.1:{s.gcs}" in out
    assert f"MAVLink api link: telemetry to udp 127.0.0.1:{s.api}" in out
    assert "QGroundControl" in out and "MAVSDK" in out and "mavproxy.py" in out


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_clean_shutdown_on_signals(sig: int) -> None:
    with sitl(speed="1") as s:
        assert heartbeat_on(s.gcs) is not None
        code = s.stop(sig)
    assert code == 0
    out = s.output()
    assert f"stopped (signal {int(sig)})" in out
    assert "Traceback" not in out
    assert "lag p50" in out and "overruns" in out


@pytest.mark.slow
def test_duration_ends_the_run_and_reports() -> None:
    gcs, api = free_port(), free_port()
    done = subprocess.run(
        [sys.executable, "-m", "gcs_scripts.cli", "sitl", "--speed", "max", "--duration", "2",
         "--no-zenoh", "--gcs", f"127.0.0.1:{gcs}", "--api", f"127.0.0.1:{api}", "--gcs-local",
         "0", "--api-local", "0"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "stopped (end of --duration) after 2.0 s simulated" in done.stdout


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--speed", "0"], "speed"),
        (["--speed", "fast"], "speed"),
        (["--instance", "300"], "--instance"),
        (["--home", "47,8"], "--home"),
        (["--home", "95,8,400"], "--home"),
        (["--gcs", "127.0.0.1:99999"], "--gcs"),
        (["--set", "NOPE=1"], "unknown parameter"),
        (["--set", "MIS_TAKEOFF_ALT=-3"], "MIS_TAKEOFF_ALT"),
        (["--set", "MIS_TAKEOFF_ALT"], "NAME=VALUE"),
        (["--params", "/nonexistent/file.toml"], "does not exist"),
        (["--duration", "-1"], "--duration"),
    ],
)
def test_refused_options_exit_2_with_the_reason(args: list[str], message: str) -> None:
    done = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "sitl", "--no-zenoh", *args],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert message in done.stderr
    assert "Traceback" not in done.stderr


def test_a_world_value_out_of_its_range_is_one_line_naming_key_value_and_range(
        tmp_path) -> None:
    path = tmp_path / "world.toml"
    path.write_text("[airframe]\nk_df_x = 1e4\n")
    done = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "sitl", "--no-zenoh",
                           "--params", str(path)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"morphquad sitl: {path}: airframe.k_df_x = 10000 is outside its physical range "
        "[0, 1] N s/m"]


@pytest.mark.slow
def test_port_in_use_is_a_clear_error() -> None:
    port = free_port()
    import socket

    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", port))
    try:
        done = subprocess.run(
            [sys.executable, "-m", "gcs_scripts.cli", "sitl", "--no-zenoh", "--gcs-local",
             str(port), "--api-local", "0", "--duration", "1"],
            capture_output=True, text=True, timeout=120)
    finally:
        blocker.close()
    assert done.returncode == 2
    assert "cannot bind" in done.stderr and "--instance" in done.stderr


def test_options_parse() -> None:
    parser = argparse.ArgumentParser()
    process.add_arguments(parser)
    opts = process._Options(parser.parse_args(["--instance", "2", "--home", "10,20,30",
                                               "--gcs", "off", "--speed", "max",
                                               "--set", "MIS_TAKEOFF_ALT=4"]))
    assert not opts.error
    assert (opts.sysid, opts.speed, opts.gcs, opts.home) == (3, None, None, (10.0, 20.0, 30.0))
    assert opts.api == ("127.0.0.1", 14542)
    assert (opts.gcs_local, opts.api_local) == (18572, 14582)
    assert opts.settings == [("MIS_TAKEOFF_ALT", 4.0)]


def test_parse_speed() -> None:
    assert pacing.parse_speed("max") is None
    assert pacing.parse_speed("1") == 1.0 and pacing.parse_speed("2.5") == 2.5
    for bad in ("0", "-1", "nan", "inf", "x"):
        with pytest.raises(ValueError):
            pacing.parse_speed(bad)


class _Clock:
    """The pacer's wall clock, stepped by the test: each reading costs 1 us (the spin loop
    ends), a sleep lasts what it was asked. What the pacer concludes is then exact."""

    def __init__(self) -> None:
        self.now = 100.0

    def perf_counter(self) -> float:
        self.now += 1e-6
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture()
def clock(monkeypatch: pytest.MonkeyPatch) -> _Clock:
    c = _Clock()
    monkeypatch.setattr(pacing, "time", c)
    return c


def test_pacer_never_runs_ahead_of_the_clock_and_counts_a_stall_as_overrun(clock) -> None:
    pacer = pacing.Pacer(2.0)
    t = 0
    pacer.start(t)
    w0 = clock.now
    for _ in range(200):  # 0.2 s simulated at 2x
        t += 1000
        pacer.wait(t)
    assert clock.now - w0 >= 0.1  # deadlines are absolute: it cannot be early
    assert pacer.stats.ticks == 200 and pacer.stats.overruns == 0
    clock.sleep(0.08)  # a stall far beyond the catch-up bound
    t += 1000
    pacer.wait(t)
    assert pacer.stats.overruns == 1
    assert pacer.stats.ticks_lost == pytest.approx(0.08 * 2.0 * 1000, abs=2)
    p50, p99, mx = pacer.lag_percentiles()
    assert mx == pytest.approx(80_000, abs=1000) and p50 <= p99 <= mx
    # after re-anchoring it paces again from where it is
    for _ in range(20):
        t += 1000
        pacer.wait(t)
    assert pacer.stats.overruns == 1


def test_unpaced_pacer_measures_the_speed(clock) -> None:
    """Ticks that take 0.1 ms of wall time each: ten times real time, as measured."""
    pacer = pacing.Pacer(None)
    t = 0
    pacer.start(t)
    for _ in range(5000):
        clock.sleep(100e-6)
        t += 1000
        pacer.wait(t)
    assert pacer.measured_speed == pytest.approx(10.0, rel=0.02)


@pytest.mark.slow
def test_bench_sitl_measures_a_real_flight() -> None:
    """The bench's figures are the run's own: its real-time factor is the simulated over the
    wall time the vehicle reported. (How fast is for ``morphquad bench`` to say.)"""
    from gcs_scripts.bench import sitl_process as bench_sitl

    cost = bench_sitl.mavlink_us_per_tick(500)
    assert math.isfinite(cost) and cost > 0
    # long enough for a client that sends its takeoff a few loaded wall seconds late (at ~30x
    # real time, 20 s were 0.7 s of wall time: under CI's load the client once came too late)
    r = bench_sitl.run_sitl("max", 120.0, zenoh=False, offboard=False, instance=95)
    assert r.flew and r.sim_s == 120.0 and r.telemetry_msgs > 0
    assert r.wall_s > 0 and r.rtf == pytest.approx(r.sim_s / r.wall_s, rel=1e-9)
    assert 0 < r.cpu_s and r.cpu_rtf == pytest.approx(r.sim_s / r.cpu_s, rel=1e-9)


@pytest.mark.slow
def test_status_file_says_what_it_bound_and_how_it_ended() -> None:
    """The spawner's readiness signal: the status object names the ports the vehicle really
    bound (here any free ones) and, once stopped, the run's summary."""
    with sitl(instance=2) as s:
        status = s.vehicle.wait_ready()
        assert status["state"] == "running" and status["pid"] == s.process.pid
        assert (status["sysid"], status["instance"], status["speed"]) == (3, 2, None)
        assert status["mavlink"]["gcs"]["remote"] == ["127.0.0.1", s.gcs]
        assert status["mavlink"]["api"]["remote"] == ["127.0.0.1", s.api]
        assert status["zenoh"] is None  # --no-zenoh
        for link in ("gcs", "api"):  # the ports it listens on are taken: by the vehicle
            assert not port_is_free(status["mavlink"][link]["local"][1])
        assert status["banner"][0].startswith("morphquad sitl: instance 2, system id 3")
        hb = heartbeat_on(s.api)
        assert hb is not None and hb.get_srcSystem() == 3
        s.stop(signal.SIGTERM)
    final = s.vehicle.status
    assert final["state"] == "stopped" and final["pid"] == status["pid"]
    assert final["summary"]["why"] == "signal 15" and final["summary"]["exit_code"] == 0
    assert final["summary"]["sim_s"] > 0
    assert not s.vehicle.status_path.exists()  # the spawner's temporary directory is gone


@pytest.mark.slow
def test_a_sitl_that_cannot_start_is_reported_with_its_last_lines() -> None:
    vehicle = Sitl(["--instance", "300", "--no-zenoh"])
    refused = r"(?s)did not start \(exited with code 2\).*--instance 300"
    with pytest.raises(SitlStartError, match=refused):
        vehicle.wait_ready(60)
    assert vehicle.status == {} and vehicle.process.returncode == 2


@pytest.mark.slow
def test_a_spawn_whose_zenoh_port_is_taken_as_it_starts_takes_the_next_instance(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Two scripts spawning at once both see instance N free; the one that loses the port
    starts on another instance instead of failing (the race is made certain here: the check
    says free for a port a socket holds)."""
    import socket

    from gcs_scripts.fleet import spawn

    first = next(n for n in spawn.SPAWN_INSTANCES
                 if port_is_free(spawn.ZENOH_PORT_BASE + n, tcp=True))
    taken = spawn.ZENOH_PORT_BASE + first
    real = spawn.port_is_free
    monkeypatch.setattr(spawn, "port_is_free", lambda port, tcp=False: port == taken
                        or real(port, tcp=tcp))
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as holder:
        holder.bind(("127.0.0.1", taken))
        holder.listen()
        vehicle = spawn.spawn_sitl("max", extra=("--duration", "30"))
        try:
            assert vehicle.status["instance"] != first
            assert vehicle.status["state"] == "running"
        finally:
            assert vehicle.stop() == 0
