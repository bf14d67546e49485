"""The Rerun view: the ``.rrd`` of a run directory (``morphquad report DIR --rerun``) checked
with Rerun's own CLI and reader against the run's streams, the live view (``morphquad view``)
fed by a SITL on loopback recording a fold, several vehicles in one recording, and Rerun's
usage analytics off for every Rerun process we start."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _bus_helpers import SyntheticSamples, client_of, vehicle_bus, wait_for
from _sitl_process import sitl
from pymavlink import mavutil
from rerun.chunk import RrdReader

from autopilot import wire
from autopilot.airframe import ARM_ZERO
from gcs_scripts.analysis import rerun_log, rerun_view
from gcs_scripts.analysis.rerun_rundir import RRD_NAME
from gcs_scripts.fleet.spawn import SPAWN_INSTANCES, stop_process
from gcs_scripts.link.ports import free_port, port_is_free

pytestmark = pytest.mark.slow  # every test here writes or reads a flight, or starts a process

ROOT = Path(__file__).resolve().parents[1]
MORPHQUAD = [sys.executable, "-m", "gcs_scripts.cli"]


def _rerun_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """The ``rerun`` CLI of the installed wheel, analytics off unless ``env`` says otherwise."""
    return subprocess.run([sys.executable, "-m", "rerun_cli", *args], capture_output=True,
                          text=True, timeout=120,
                          env=rerun_log.analytics_off_environment() if env is None else env)


def _entities(path: Path) -> dict[str, list]:
    """{entity path: [pyarrow record batch of each chunk]} of a recording, by Rerun's reader."""
    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def _rows(batches: list, name: str) -> tuple[np.ndarray, list]:
    """(sim_time [us], the rows' values) of one component over all temporal chunks, sorted by
    time."""
    t, v = [], []
    for rb in batches:
        if "sim_time" not in rb.schema.names or name not in rb.schema.names:
            continue
        t.append(rb.column("sim_time").cast("int64").to_numpy() // 1000)
        v.extend(rb.column(name).to_pylist())
    times = np.concatenate(t)
    order = np.argsort(times, kind="stable")
    return times[order], [v[k] for k in order]


def _column(batches: list, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``_rows`` of a component of fixed size per row, as an (n x size) array."""
    t, v = _rows(batches, name)
    return t, np.array([np.asarray(x, dtype=float).reshape(-1) for x in v])


def _arm_angles(ents: dict[str, list], root: str) -> tuple[np.ndarray, np.ndarray]:
    """(t_us, sigma (n x 4)) from the four arm transforms: rotation about z minus the arm's
    zero direction."""
    times, angles = None, []
    for i in range(4):
        t, q = _column(ents[f"{root}/body/structure/arm{i + 1}"], "Transform3D:quaternion")
        q = q.reshape(len(t), 4)  # x, y, z, w
        angle = 2.0 * np.arctan2(q[:, 2], q[:, 3]) - ARM_ZERO[i]
        angles.append(np.mod(angle + 0.5 * np.pi, 2 * np.pi) - 0.5 * np.pi)
        times = t
    assert times is not None
    return times, np.stack(angles, axis=1)


# --- the run directory ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def square_rrd(offline_flights, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A copy of the offline square (st) with its flight.rrd written by ``morphquad report
    --rerun``, in a home of its own where Rerun would keep its analytics files."""
    root = tmp_path_factory.mktemp("square-rrd")
    run = root / "square"
    shutil.copytree(offline_flights[("square", "st")].path, run)
    home = root / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "FORCE_RERUN_ANALYTICS")}
    env.update(HOME=str(home), XDG_CONFIG_HOME=str(home / "config"),
               XDG_DATA_HOME=str(home / "data"), RUST_LOG="debug")
    done = subprocess.run([*MORPHQUAD, "report", str(run), "--rerun", "--no-figures"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)
    assert done.returncode == 0, done.stderr
    assert f"wrote      {run / RRD_NAME}" in done.stdout
    return run, home


def test_rrd_of_a_square_flight_passes_rerun_rrd_verify(square_rrd) -> None:
    run, _home = square_rrd
    done = _rerun_cli("rrd", "verify", str(run / RRD_NAME))
    assert done.returncode == 0, done.stderr
    assert "1 file verified without error" in done.stdout + done.stderr


def test_rrd_holds_the_vehicle_its_arms_paths_and_series_over_the_flight(square_rrd) -> None:
    from gcs_scripts.runs.rundir import open_run

    run_dir, _home = square_rrd
    ents = _entities(run_dir / RRD_NAME)
    root = "/world/v1"
    expected = {f"{root}/body", f"{root}/body/cog", f"{root}/body/structure",
                f"{root}/body/structure/box", f"{root}/path", f"{root}/reference_path",
                f"{root}/reference", "/status/v1", "/events/v1"}
    expected |= {f"{root}/body/structure/arm{i}{part}" for i in range(1, 5)
                 for part in ("", "/rod", "/rotor", "/thrust")}
    expected |= {f"/plots/{q}/v1" for q in ("position_error_m", "thrust_u1_n", "torques_u2_u4_nm",
                                            "rotor_speed_rad_s", "arm_angle_deg")}
    assert expected <= set(ents), sorted(expected - set(ents))

    state = open_run(run_dir).stream("state")
    t0, t1 = int(state["t_us"][0]), int(state["t_us"][-1])
    t_body, pos = _column(ents[f"{root}/body"], "Transform3D:translation")
    # the scene at 50 Hz over the whole flight
    assert t_body[0] == t0 and t1 - t_body[-1] < 20_000
    np.testing.assert_array_equal(np.diff(t_body), 20_000)
    rows = np.searchsorted(state["t_us"], t_body)
    np.testing.assert_array_equal(state["t_us"][rows], t_body)
    np.testing.assert_allclose(pos, state["pos"][rows], atol=1e-5)  # float32 in Rerun
    # the series at 100 Hz
    t_series, deg = _column(ents["/plots/arm_angle_deg/v1"], "Scalars:scalars")
    np.testing.assert_array_equal(np.diff(t_series), 10_000)
    assert t_series[0] == t0 and t1 - t_series[-1] < 10_000
    rows = np.searchsorted(state["t_us"], t_series)
    np.testing.assert_allclose(deg, np.degrees(state["sigma"][rows]), atol=1e-9)
    for quantity in ("position_error_m", "rotor_speed_rad_s"):
        t_q, _ = _column(ents[f"/plots/{quantity}/v1"], "Scalars:scalars")
        assert t_q[0] <= t0 + 10_000 and t1 - t_q[-1] < 10_000
    # the path reaches the end of the flight and, in a run directory, holds all of it
    t_path, strips = _rows(ents[f"{root}/path"], "LineStrips3D:strips")
    assert t1 - t_path[-1] < 500_000
    last = np.array(strips[-1][0])
    np.testing.assert_allclose(last[0], state["pos"][0], atol=1e-5)
    assert len(last) >= 0.99 * (t_path[-1] - t0) / 100_000  # points at 10 Hz
    # the simulation clock is the one timeline
    timelines = {name for c in RrdReader(run_dir / RRD_NAME).stream().to_chunks()
                 for name in c.timeline_names}
    assert timelines == {"sim_time"}


def test_rrd_arm_angles_equal_the_runs_stream_at_sampled_times(square_rrd) -> None:
    """The square flies X -> Y -> YI -> H -> T -> O: every arm moves, and the transforms
    follow the measured angles at every logged time."""
    from gcs_scripts.runs.rundir import open_run

    run_dir, _home = square_rrd
    state = open_run(run_dir).stream("state")
    t, sigma = _arm_angles(_entities(run_dir / RRD_NAME), "/world/v1")
    rows = np.searchsorted(state["t_us"], t)
    np.testing.assert_array_equal(state["t_us"][rows], t)
    np.testing.assert_allclose(sigma, state["sigma"][rows], atol=2e-6)  # float32 quaternions
    # the configurations the square visits are all there
    for cfg in wire.CONFIGURATIONS:
        assert np.any(np.all(np.abs(sigma - cfg.sigma) < 1e-3, axis=1)), cfg.name


def test_rrd_of_a_run_directory_follows_its_vehicle(square_rrd) -> None:
    """The file's layout (its blueprint store) has the 3-D camera track the vehicle's body."""
    run_dir, _home = square_rrd
    reader = RrdReader(run_dir / RRD_NAME)
    [layout] = reader.blueprints()
    tracked = [value for chunk in reader.stream(store=layout).to_chunks()
               for name, column in zip(chunk.to_record_batch().schema.names,
                                       chunk.to_record_batch().columns, strict=True)
               if name == "EyeControls3D:tracking_entity" for value in column.to_pylist()]
    assert tracked == [["world/v1/body"]]


def test_report_rerun_of_a_bad_directory_is_a_clear_error(tmp_path: Path) -> None:
    done = subprocess.run([*MORPHQUAD, "report", str(tmp_path / "nothing"), "--rerun"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 1
    assert "no such directory" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "nothing").exists()


# --- analytics -----------------------------------------------------------------------------------


def _analytics_files(home: Path) -> list[Path]:
    return [p for p in home.rglob("*") if "analytics" in str(p.relative_to(home))]


def test_rerun_analytics_are_off_for_the_rerun_processes_we_start(tmp_path: Path) -> None:
    """The installed Rerun CLI run with our environment keeps no analytics (it says so in its
    log, and writes no analytics config or event file); the same command without it does,
    which shows that the check can fail."""
    rrd = tmp_path / "one.rrd"
    rec = rerun_log.new_recording()
    rec.save(str(rrd))
    rerun_log.log_world(rec)
    rec.flush()
    rec.disconnect()

    def home_env(name: str) -> tuple[Path, dict[str, str]]:
        home = tmp_path / name
        home.mkdir()
        env = {k: v for k, v in os.environ.items() if k not in ("CI", "FORCE_RERUN_ANALYTICS")}
        env.update(HOME=str(home), XDG_CONFIG_HOME=str(home / "config"),
                   XDG_DATA_HOME=str(home / "data"), RUST_LOG="debug")
        return home, env

    home, env = home_env("ours")
    done = _rerun_cli("rrd", "verify", str(rrd), env=rerun_log.analytics_off_environment(env))
    assert done.returncode == 0, done.stderr
    assert "Analytics disabled" in done.stderr
    assert _analytics_files(home) == []

    forced = rerun_log.analytics_off_environment({**env, "FORCE_RERUN_ANALYTICS": "1"})
    assert forced["CI"] == "1" and "FORCE_RERUN_ANALYTICS" not in forced

    home, env = home_env("theirs")
    done = _rerun_cli("rrd", "verify", str(rrd), env=env)
    assert done.returncode == 0, done.stderr
    assert (home / "config" / "rerun" / "analytics.json").is_file()  # Rerun's default: on


def test_report_rerun_leaves_no_analytics_files(square_rrd) -> None:
    _run, home = square_rrd
    assert _analytics_files(home) == []


def test_the_spawned_viewer_runs_with_analytics_off_on_loopback(tmp_path: Path,
                                                                monkeypatch) -> None:
    """A real Rerun server started by the view's spawner (its gRPC server only: no display
    here): its environment has analytics off, it listens on loopback, and it stays up when
    the view ends (its own session); the test stops it by its pid."""
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.setenv("FORCE_RERUN_ANALYTICS", "1")
    port = free_port(tcp=True)
    command = [*rerun_view.viewer_command(port), "--serve-grpc"]
    process = rerun_view.spawn_viewer(port, command=command)
    assert process is not None
    try:
        environ = Path(f"/proc/{process.pid}/environ").read_bytes().split(b"\0")
        assert b"CI=1" in environ
        assert not any(e.startswith(b"FORCE_RERUN_ANALYTICS=") for e in environ)
        assert "--bind" in command and command[command.index("--bind") + 1] == "127.0.0.1"
        assert os.getsid(process.pid) == process.pid
        assert rerun_view.spawn_viewer(port, command=command) is None  # one is there: reused
    finally:
        # `python -m rerun_cli` runs the viewer binary as its child, in the session the
        # spawner opened: stop the whole group, or the binary outlives the test
        os.killpg(process.pid, signal.SIGTERM)
        stop_process(process)


# --- the live view -------------------------------------------------------------------------------


def _free_instance() -> int:
    return next(n for n in SPAWN_INSTANCES[20:] if port_is_free(wire.ZENOH_PORT_BASE + n,
                                                                tcp=True))


def _wait_line(process: subprocess.Popen, text: str, timeout_s: float) -> list[str]:
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    assert process.stderr is not None
    while time.monotonic() < deadline:
        line = process.stderr.readline()
        if not line:
            break
        lines.append(line)
        if text in line:
            return lines
    raise AssertionError(f"no {text!r} from morphquad view; it said: {''.join(lines)}")


def test_live_view_of_a_sitl_records_a_fold(tmp_path: Path) -> None:
    """``morphquad view`` on the bus of a SITL on loopback, the fold to H commanded over
    MAVLink: the recording holds the arms at X, then moving, then at H; SIGTERM ends the view
    cleanly (exit 0, the file complete and verified)."""
    out = tmp_path / "fold.rrd"
    instance = _free_instance()
    with sitl(instance=instance, zenoh=True, speed="1") as vehicle:
        view = subprocess.Popen(
            [*MORPHQUAD, "view", "--sysid", str(vehicle.sysid), "--no-spawn-viewer",
             "--save", str(out), "--duration", "60"],
            cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
        try:
            _wait_line(view, f"vehicle {vehicle.sysid} joined", 60)
            gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.gcs_local}",
                                             source_system=255)
            try:
                gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
                gcs.mav.command_long_send(vehicle.sysid, 1, wire.MAV_CMD_FOLD, 0,
                                          wire.CONFIG_BY_NAME["H"].id, 1.0, 0, 0, 0, 0, 0)
                deadline = time.monotonic() + 20
                result = None
                while time.monotonic() < deadline and result != 0:
                    ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=1)
                    if ack is not None and ack.command == wire.MAV_CMD_FOLD:
                        result = ack.result
                assert result == 0, "the fold to H was not accepted"
            finally:
                gcs.close()
            time.sleep(0.5)  # the view's next drains
            view.send_signal(signal.SIGTERM)
            _, err = view.communicate(timeout=30)
        finally:
            if view.poll() is None:
                stop_process(view)
    assert view.returncode == 0, err
    assert "Traceback" not in err and "view: SIGTERM" in err
    assert _rerun_cli("rrd", "verify", str(out)).returncode == 0
    t, sigma = _arm_angles(_entities(out), f"/world/v{vehicle.sysid}")
    x, h = np.array(wire.CONFIG_BY_NAME["X"].sigma), np.array(wire.CONFIG_BY_NAME["H"].sigma)
    # the servos hold their set point to within a degree
    at_x = np.all(np.abs(sigma - x) < 0.02, axis=1)
    at_h = np.all(np.abs(sigma - h) < 0.02, axis=1)
    moving = ~(at_x | at_h)
    assert at_x[0] and at_h[-1], ("the recording starts in X and ends in H", sigma[[0, -1]])
    first_h = int(np.argmax(at_h))
    # the 1 s transition at 50 Hz on the simulation clock: one frame per 20 ms, ~50 frames
    # (the bus may drop a few under load)
    assert 40 <= moving[:first_h].sum() <= 55, moving[:first_h].sum()
    assert np.all(np.diff(t // 20_000) >= 1)


def test_several_vehicles_go_into_one_recording(tmp_path: Path) -> None:
    """Two vehicles' buses, one view joined to both: two vehicles in one recording."""
    out = tmp_path / "two.rrd"
    ports = {7: free_port(tcp=True), 8: free_port(tcp=True)}
    buses = {n: vehicle_bus(p, sysid=n) for n, p in ports.items()}
    for bus in buses.values():
        bus.open()
    try:
        options = rerun_view.ClientOptions(connect=tuple(
            c for p in ports.values() for c in client_of(p).connect))
        rec = rerun_log.new_recording()
        rec.save(str(out))
        view = rerun_view.LiveView(rec, options).start()
        try:
            wait_for(lambda: all(b.subscribed for b in buses.values()), what="the subscriptions")
            sources = {n: SyntheticSamples() for n in buses}
            for k in range(1500):
                for n, bus in buses.items():
                    bus.publish(sources[n].records((k + 1) * 1000))
                if k % 50 == 0:
                    view.drain()
                    time.sleep(0.005)
            for bus in buses.values():
                bus.flush()
            wait_for(lambda: (view.drain() or view.samples["state"] >= 2 * 1400),
                     what="the samples of both vehicles")
        finally:
            view.close()
            rec.flush()
            rec.disconnect()
    finally:
        for bus in buses.values():
            bus.close()
    ents = _entities(out)
    for n in ports:
        t, pos = _column(ents[f"/world/v{n}/body"], "Transform3D:translation")
        np.testing.assert_allclose(pos, SyntheticSamples.expected_pos(t), atol=1e-5)
        assert f"/plots/arm_angle_deg/v{n}" in ents


def test_view_refuses_options_that_would_show_nothing(tmp_path: Path) -> None:
    for args, text in ((["--no-spawn-viewer"], "needs --save"),
                       (["--save", str(tmp_path / "x.txt"), "--no-spawn-viewer"], ".rrd"),
                       (["--sysid", "0", "--save", str(tmp_path / "x.rrd")], "--sysid"),
                       (["--duration", "0", "--save", str(tmp_path / "x.rrd")], "--duration")):
        done = subprocess.run([*MORPHQUAD, "view", *args], capture_output=True, text=True,
                              timeout=60, cwd=ROOT)
        assert done.returncode == 2 and text in done.stderr, (args, done.stderr)
        assert not any(tmp_path.iterdir())


def test_ctrl_c_ends_the_view_cleanly_and_keeps_the_recording(tmp_path: Path) -> None:
    """SIGINT (Ctrl-C) with no vehicle on the bus yet: exit 0, no traceback, the session left
    (the process ends), the .rrd complete."""
    out = tmp_path / "empty.rrd"
    view = subprocess.Popen(
        [*MORPHQUAD, "view", "--connect", f"tcp/127.0.0.1:{free_port(tcp=True)}",
         "--no-spawn-viewer", "--save", str(out)],
        cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    try:
        _wait_line(view, "view: listening on the bus", 60)
        view.send_signal(signal.SIGINT)
        _, err = view.communicate(timeout=30)
    finally:
        if view.poll() is None:
            stop_process(view)
    assert view.returncode == 0, err
    assert "Traceback" not in err and "view: SIGINT: no samples" in err
    assert _rerun_cli("rrd", "verify", str(out)).returncode == 0
