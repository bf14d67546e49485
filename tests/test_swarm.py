"""``morphquad swarm``: the formation and each vehicle's command line, refused options, and the
real thing: K vehicles on one ground-station port at their formation slots, stopped together on
SIGTERM, when one dies, at the end of --duration, and even when the swarm is killed outright
(every vehicle's pid is checked gone)."""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time

import pytest
from _guides_spawn import ROOT, pid_alive, swarm, wait_gone
from _sitl_process import heartbeat_on

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot.frames import TangentPlane  # noqa: E402
from autopilot.wire import API_LOCAL_BASE, DEFAULT_HOME, GCS_LOCAL_BASE  # noqa: E402
from gcs_scripts.fleet import swarm as swarm_module  # noqa: E402
from gcs_scripts.link.ports import free_port, port_is_free  # noqa: E402
from sitl import process  # noqa: E402

pytestmark = pytest.mark.slow  # every test here runs a vehicle process or flight

WALL = 60.0


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    swarm_module.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_formation_offsets_and_homes() -> None:
    assert swarm_module.formation_offsets(3, 3.0) == [(0.0, 0.0), (3.0, 0.0), (6.0, 0.0)]
    grid = swarm_module.formation_offsets(5, 2.0, "grid")
    assert grid == [(0.0, 0.0), (2.0, 0.0), (4.0, 0.0), (0.0, 2.0), (2.0, 2.0)]
    home = DEFAULT_HOME
    plane = TangentPlane(*home)
    for (east, north), (lat, lon, alt) in zip(grid, swarm_module.slot_homes(home, grid),
                                              strict=True):
        e, n, u = plane.to_local(lat, lon, alt)
        assert (e, n, u) == pytest.approx((east, north, 0.0), abs=1e-6)
    with pytest.raises(swarm_module.SwarmError, match="formation"):
        swarm_module.formation_offsets(2, 1.0, "circle")


def test_plan_gives_each_vehicle_its_instance_ports_and_home() -> None:
    specs = swarm_module.plan(_args("--count", "3", "--first-instance", "4", "--spacing", "5",
                                    "--api", "127.0.0.1:20000", "--zenoh-port", "21000",
                                    "--speed", "max", "--set", "MIS_TAKEOFF_ALT=4",
                                    "--zenoh-connect", "tcp/10.0.0.1:7447"))
    assert [s.sysid for s in specs] == [5, 6, 7]
    sitl_parser = argparse.ArgumentParser()
    process.add_arguments(sitl_parser)
    plane = TangentPlane(*process.DEFAULT_HOME)
    for i, spec in enumerate(specs):
        sitl_args = sitl_parser.parse_args(list(spec.argv))  # the SITL accepts it as it is
        opts = process._Options(sitl_args)
        assert not opts.error
        assert (opts.instance, opts.sysid, opts.speed) == (4 + i, 5 + i, None)
        assert opts.gcs == ("127.0.0.1", 14550)  # one ground-station port for all
        assert opts.api == ("127.0.0.1", 20000 + i)
        assert (opts.gcs_local, opts.api_local) == (18570 + 4 + i, 14580 + 4 + i)
        assert opts.settings == [("MIS_TAKEOFF_ALT", 4.0)]
        assert sitl_args.zenoh_listen == [f"tcp/127.0.0.1:{21000 + i}"]
        assert sitl_args.zenoh_connect == ["tcp/10.0.0.1:7447"]
        east, north, _ = plane.to_local(*opts.home)
        assert (east, north) == pytest.approx((5.0 * i, 0.0), abs=0.01)
    # defaults: the SITL's own instance rule
    default = swarm_module.plan(_args("--count", "2"))
    sitl_args = sitl_parser.parse_args(list(default[1].argv))
    opts = process._Options(sitl_args)
    assert opts.api == ("127.0.0.1", 14541) and sitl_args.zenoh_listen == ["tcp/127.0.0.1:7448"]
    assert (opts.config.world, opts.config.gains) == ("realistic", "robust")  # sitl's default
    paper = swarm_module.plan(_args("--count", "2", "--world", "paper", "--gains", "robust"))
    opts = process._Options(sitl_parser.parse_args(list(paper[1].argv)))
    assert (opts.config.world, opts.config.gains) == ("paper", "robust")
    client = swarm_module.plan(_args("--count", "2", "--zenoh-mode", "client",
                                     "--zenoh-connect", "tcp/127.0.0.1:7447",
                                     "--local-ports", "any"))
    sitl_args = sitl_parser.parse_args(list(client[0].argv))
    assert sitl_args.zenoh_mode == "client" and not sitl_args.zenoh_listen
    assert (sitl_args.gcs_local, sitl_args.api_local) == (0, 0)


@pytest.mark.parametrize(("argv", "message"), [
    (["--count", "0"], "--count"),
    (["--count", "255"], "instances must stay"),
    (["--count", "5", "--first-instance", "250"], "--first-instance"),
    (["--count", "2", "--spacing", "0"], "--spacing"),
    (["--count", "2", "--speed", "fast"], "--speed"),
    (["--count", "2", "--api", "127.0.0.1:65535"], "--api"),
    (["--count", "2", "--home", "47,8"], "--home"),
    (["--count", "2", "--zenoh-mode", "client"], "--zenoh-connect"),
    (["--count", "2", "--duration", "-1"], "--duration"),
    (["--count", "2", "--formation", "circle"], "--formation"),
])
def test_refused_options_exit_2_with_the_reason(argv: list[str], message: str) -> None:
    done = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "swarm", *argv],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert done.returncode == 2
    assert message in done.stderr and "Traceback" not in done.stderr


def _positions_on(port: int, count: int) -> tuple[dict[int, tuple[float, float]], set[int]]:
    """Listen where the vehicles send ground-station telemetry (as QGroundControl does): the
    global position of every system id, and the UDP source port each one sends from."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(1.0)
    parser = mavutil.mavlink.MAVLink(None)
    parser.robust_parsing = True
    positions: dict[int, tuple[float, float]] = {}
    sources: dict[int, int] = {}
    try:
        end = time.monotonic() + WALL
        while len(positions) < count and time.monotonic() < end:
            try:
                data, (_host, src_port) = sock.recvfrom(65535)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or ():
                if m.get_type() == "GLOBAL_POSITION_INT":
                    positions[m.get_srcSystem()] = (m.lat * 1e-7, m.lon * 1e-7)
                    sources[m.get_srcSystem()] = src_port
    finally:
        sock.close()
    return positions, set(sources.values())


def _heartbeat_sysid(port: int) -> int | None:
    hb = heartbeat_on(port, WALL)
    return None if hb is None else hb.get_srcSystem()


def test_swarm_flies_a_formation_on_one_gcs_port_and_stops_all() -> None:
    # the paper world: the positions checked to 5 cm are the exact state (an EKF's are ~1 m)
    with swarm(3, "--spacing", "4", "--world", "paper") as run:
        positions, sources = _positions_on(run.gcs, 3)
        assert set(positions) == {1, 2, 3}  # one ground-station port, three system ids
        assert len(sources) == 3  # each from its own socket: a GCS answers each one apart
        plane = TangentPlane(*process.DEFAULT_HOME)
        for sysid, (lat, lon) in positions.items():
            east, north, _ = plane.to_local(lat, lon, 0.0)
            assert (east, north) == pytest.approx((4.0 * (sysid - 1), 0.0), abs=0.05)
        for i in range(3):  # and each its own API port
            assert _heartbeat_sysid(run.api + i) == i + 1
        assert all(pid_alive(p) for p in run.pids.values())
        code = run.spawned.stop(signal.SIGTERM)
    assert code == 0
    assert wait_gone(list(run.pids.values())) == []
    out = run.output()
    assert out.count("morphquad sitl: stopped (signal 15)") == 3
    assert "morphquad swarm: all stopped" in out and "Traceback" not in out


def test_swarm_stops_the_others_when_one_dies_and_says_which() -> None:
    with swarm(2) as run:
        os.kill(run.pids[2], signal.SIGKILL)
        code = run.spawned.process.wait(timeout=WALL)
    assert code == 1
    assert wait_gone(list(run.pids.values())) == []
    out = run.output()
    assert f"vehicle 2 (system id 2, pid {run.pids[2]}) killed by SIGKILL" in out
    assert "stopping the others" in out
    assert "[1] morphquad sitl: stopped (signal 15)" in out


def test_swarm_killed_outright_leaves_no_vehicle_behind() -> None:
    with swarm(2) as run:
        run.spawned.process.kill()
        run.spawned.process.wait(timeout=WALL)
        assert wait_gone(list(run.pids.values())) == []


def test_duration_ends_every_vehicle_and_the_swarm_cleanly() -> None:
    # so short that at --speed max the first vehicle may be done before the last is up
    gcs, api = free_port(), free_port(count=3)
    done = subprocess.run(
        [sys.executable, "-m", "gcs_scripts.cli", "swarm", "--count", "3", "--speed", "max",
         "--duration", "0.5", "--no-zenoh", "--local-ports", "any", "--gcs", f"127.0.0.1:{gcs}",
         "--api", f"127.0.0.1:{api}"], capture_output=True, text=True, timeout=180, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.count("stopped (end of --duration) after 0.5 s simulated") == 3
    assert all(f"vehicle {i}: system id {i}" in done.stdout for i in (1, 2, 3))


def _free_instance_pair() -> int:
    """An instance N whose default local ports (and N+1's) are free now."""
    for n in range(120, 250, 2):
        ports = [GCS_LOCAL_BASE + n, GCS_LOCAL_BASE + n + 1, API_LOCAL_BASE + n,
                 API_LOCAL_BASE + n + 1]
        if all(port_is_free(p) for p in ports):
            return n
    raise RuntimeError("no free instance pair")


def test_a_vehicle_that_cannot_start_is_named_and_the_others_stopped() -> None:
    first = _free_instance_pair()
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", API_LOCAL_BASE + first + 1))  # the second vehicle's API port
    gcs, api = free_port(), free_port(count=2)
    try:
        done = subprocess.run(
            [sys.executable, "-m", "gcs_scripts.cli", "swarm", "--count", "2", "--speed", "max",
             "--first-instance", str(first), "--no-zenoh", "--gcs", f"127.0.0.1:{gcs}",
             "--api", f"127.0.0.1:{api}"], capture_output=True, text=True, timeout=180,
            cwd=ROOT)
    finally:
        blocker.close()
    assert done.returncode == 1
    second = first + 2  # system id of instance first + 1
    assert f"vehicle {second} (system id {second}" in done.stdout
    assert "did not start: exited with code 2" in done.stdout
    assert "cannot bind" in done.stdout
    assert "morphquad swarm: all stopped" in done.stdout
