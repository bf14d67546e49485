"""``morphquad sitl``: the vehicle as a process, flown over MAVLink (and watched over Zenoh).

    morphquad sitl [--instance N] [--speed 1|N|max] [--controller NAME]
                   [--world paper|realistic] [--gains paper|robust] [--params FILE]
                   [--set NAME=VALUE] [--home LAT,LON,ALT]
                   [--gcs HOST:PORT] [--api HOST:PORT] [--bind HOST]
                   [--signing-key FILE] [--state-dir DIR] [--insecure] ...

The 1 ms loop of DESIGN.md with the plant, the autopilot (flight modes as its guidance) and
MAVLink 2 over UDP: telemetry to 127.0.0.1:14550 (ground-station profile) and to
127.0.0.1:14540+N (API profile), replies to whoever writes, system id N+1, as PX4 SITL. One line
per link says where to connect. The world is the realistic one (sitl/worlds.py: sensors, the
EKF, the robust gains) unless ``--world`` or the ``--params`` file names another. SIGINT /
SIGTERM stop it cleanly (sockets and the Zenoh session closed, a summary of the pacing
printed).

``--status-file PATH`` is the same for programs: one JSON object, written (atomically) when
the loop starts — ``"state": "running"``, the pid, system id, instance, speed (null: max),
controller, world, home, the MAVLink sockets it bound (``mavlink.gcs`` / ``mavlink.api``: ``local``
and ``remote`` [host, port]), its Zenoh session (mode, listen, connect; null without a bus)
and the start-up lines it printed (``banner``) — and written again when it stops, with
``"state": "stopped"`` and the run's ``summary``.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import signal
import socket
import sys
import time
import traceback
from dataclasses import replace
from pathlib import Path

from autopilot.controllers import GAIN_PRESETS, controller_names, describe
from autopilot.mavlink.link import API_PROFILE, GCS_PROFILE
from autopilot.mavlink.params import identity_specs
from autopilot.mavlink.signing import KeyStore, parse_key
from autopilot.mavlink.vehicle import MavlinkVehicle
from autopilot.modes import Commander
from autopilot.modes.settings import NAV_PARAM_SPECS, nav_params
from autopilot.params import ParamTable, parse_assignment
from autopilot.vehicle import onboard_specs
from autopilot.wire import (
    API_LOCAL_BASE,
    API_REMOTE_BASE,
    DEFAULT_HOME,
    GCS_LOCAL_BASE,
    GCS_REMOTE_PORT,
    MAX_INSTANCE,
    ZENOH_PORT_BASE,
    sysid_of_instance,
)
from sitl import bus as state_bus
from sitl.batched import BatchedSitl
from sitl.build import mavlink_vehicle
from sitl.config import Wind, load_config
from sitl.exposure import exposure_refusal
from sitl.loop import SimLoop
from sitl.pacing import Pacer, parse_speed, set_timer_slack_ns
from sitl.plant import Plant
from sitl.udp import MavlinkEndpoint, UdpPort, parse_address
from sitl.wind import wind_param_specs
from sitl.worlds import REALISTIC, WORLDS

#: Link-loss timeouts at --speed max are scaled by this many times the measured speed, so
#: that a burst of speed does not trip them.
MAX_SPEED_MARGIN = 2.0
#: Until the speed has been measured, --speed max assumes this factor for the timeouts.
MAX_SPEED_GUESS = 200.0
#: At --speed max the sockets are read every this many ticks (10 ms simulated: at 100x, a
#: tenth of a millisecond of wall time), the compiled stretches between (``sitl.batched``).
MAX_SPEED_POLL_TICKS = 10
#: ... and the wall clock checked for the >= 1 Hz heartbeat every this many (a multiple of the
#: polls, so that the checks cut no stretch of their own; 1 ms of wall time at 100x).
MAX_SPEED_WALL_CHECK_TICKS = 10 * MAX_SPEED_POLL_TICKS
#: Give up after this many loop errors in a row.
MAX_ERRORS_IN_A_ROW = 100
#: The signing timestamp is written to the key file this often [wall s] (spec: >= 1/min).
SIGNING_PERSIST_S = 30.0


def warm_up_kernels() -> None:
    """Compile (or load from the cache) the flight modes' and telemetry's kernels."""
    import numpy as np

    from autopilot import frames
    from autopilot.modes import trajectory
    from autopilot.reference import REF_LEN

    trajectory.evaluate(trajectory.hold_segment(0.0, np.zeros(3), 0.0), 0.0, np.zeros(REF_LEN))
    orbit = trajectory.orbit_segment(0.0, (0.0, 0.0), 1.0, 1.0, 0.0, 1.0, 1.0, 0, 0.0)
    trajectory.evaluate(orbit, 0.5, np.zeros(REF_LEN))
    frames.snapshot(np.zeros(24))


class _Stop:
    """Set by SIGINT / SIGTERM; the loop checks it between ticks."""

    def __init__(self) -> None:
        self.requested = False
        self.signal = 0

    def __call__(self, signum: int, _frame: object) -> None:
        self.requested = True
        self.signal = signum


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--instance", type=int, default=0, metavar="N",
                        help=f"vehicle instance: system id N+1, API port {API_REMOTE_BASE}+N, "
                             f"local ports {GCS_LOCAL_BASE}+N and {API_LOCAL_BASE}+N, Zenoh "
                             f"tcp/127.0.0.1:{ZENOH_PORT_BASE}+N (default 0)")
    parser.add_argument("--speed", default="1", metavar="1|N|max",
                        help="simulated time per wall time: 1 (real time, default), N, or max "
                             "(as fast as possible)")
    parser.add_argument("--controller", choices=controller_names(), default=None,
                        help=f"{describe()} (default: the CTL_TYPE parameter)")
    parser.add_argument("--world", choices=WORLDS, default=None,
                        help="the simulated world (sitl/worlds.py): paper (the paper's) or "
                             "realistic (rotor chain, wind, sensors, the fidelity terms, a model "
                             "mismatch, the sensors and the EKF); "
                             "default: the --params file's world, else realistic")
    parser.add_argument("--gains", choices=GAIN_PRESETS, default=None,
                        help="the controllers' gain preset: paper (Table 4) or robust "
                             "(docs/gains.md); --set and PARAM_SET change single gains over it; "
                             "default: the --params file's gains, else the world's (paper: "
                             "paper, realistic: robust)")
    parser.add_argument("--params", default=None, metavar="FILE",
                        help="TOML file overriding the simulated world, laid over the --world "
                             "preset (sitl/default.toml)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="parameter at boot, repeatable, e.g. MIS_TAKEOFF_ALT=5 or "
                             "SIM_WIND_SPD=4 (the wind's, over the --params file's [wind])")
    parser.add_argument("--home", default=None, metavar="LAT,LON,ALT",
                        help="origin of the local frame and first home, degrees and m AMSL "
                             f"(default {','.join(str(v) for v in DEFAULT_HOME)})")
    parser.add_argument("--gcs", default=None, metavar="HOST:PORT",
                        help="ground-station link: where telemetry goes (default "
                             f"127.0.0.1:{GCS_REMOTE_PORT}); 'off' for no such link")
    parser.add_argument("--api", default=None, metavar="HOST:PORT",
                        help=f"API link: where telemetry goes (default 127.0.0.1:"
                             f"{API_REMOTE_BASE}+N); 'off' for no such link")
    parser.add_argument("--gcs-local", type=int, default=None, metavar="PORT",
                        help=f"local port of the ground-station link (default {GCS_LOCAL_BASE}"
                             "+N; 0: any free port)")
    parser.add_argument("--api-local", type=int, default=None, metavar="PORT",
                        help=f"local port of the API link (default {API_LOCAL_BASE}+N; 0: any)")
    parser.add_argument("--bind", default="127.0.0.1", metavar="HOST",
                        help="address the MAVLink sockets bind to (default 127.0.0.1, loopback "
                             "only; 0.0.0.0 accepts other machines, and needs signing or "
                             "--insecure)")
    parser.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                        help="MAVLink 2 signing key: 32 raw bytes, PX4's 40-byte key file or 64 "
                             "hex digits; kept in the state directory (signing is then "
                             "required unless MAV_SIGN_CFG=0)")
    parser.add_argument("--state-dir", type=Path, default=None, metavar="DIR",
                        help="where the vehicle keeps its signing key and timestamp (default "
                             "$XDG_STATE_HOME/morphquad/instance-N, ~/.local/state/...)")
    parser.add_argument("--insecure", action="store_true",
                        help="allow a non-loopback --bind or --zenoh-listen without signing "
                             "(anyone who reaches the ports can fly the vehicle)")
    parser.add_argument("--duration", type=float, default=0.0, metavar="S",
                        help="stop after S simulated seconds (default 0: run until stopped)")
    parser.add_argument("--status-file", type=Path, default=None, metavar="PATH",
                        help="write a JSON object to PATH when the loop starts (pid, system id, "
                             "instance, speed, controller, home, the MAVLink and Zenoh "
                             "endpoints bound) and again when it stops (with the run's summary)")
    state_bus.add_bus_arguments(parser)


class _Options:
    """The command line, checked; ``error`` says what is wrong."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.error = ""
        try:
            self._parse(args)
        except ValueError as exc:
            self.error = str(exc)

    def _parse(self, args: argparse.Namespace) -> None:
        n = args.instance
        if not 0 <= n <= MAX_INSTANCE:
            raise ValueError(f"--instance {n} outside 0..{MAX_INSTANCE} (system id N+1 must be "
                             f"1..{sysid_of_instance(MAX_INSTANCE)})")
        self.instance, self.sysid = n, sysid_of_instance(n)
        self.speed = parse_speed(args.speed)
        self.home = DEFAULT_HOME if args.home is None else parse_home(args.home)
        self.gcs = self._remote(args.gcs, GCS_REMOTE_PORT, "--gcs")
        self.api = self._remote(args.api, API_REMOTE_BASE + n, "--api")
        self.gcs_local = GCS_LOCAL_BASE + n if args.gcs_local is None else args.gcs_local
        self.api_local = API_LOCAL_BASE + n if args.api_local is None else args.api_local
        for name, port in (("--gcs-local", self.gcs_local), ("--api-local", self.api_local)):
            if not 0 <= port <= 65535:
                raise ValueError(f"{name} {port} outside 0..65535")
        self.bind = args.bind
        if args.duration < 0 or not math.isfinite(args.duration):
            raise ValueError("--duration must be >= 0")
        self.duration_us = int(args.duration * 1e6)
        # a SITL is flown from ground tools: it meets what a real vehicle meets unless asked
        self.config = load_config(args.params, args.world, default_world=REALISTIC)
        if getattr(args, "gains", None) is not None:
            self.config = replace(self.config, gains=args.gains)
        self.settings = [self._assignment(text) for text in args.set]
        self.status_file = getattr(args, "status_file", None)
        self.key_store = KeyStore(args.state_dir or default_state_dir(n))
        self.signing_key_file = args.signing_key
        self.insecure = args.insecure

    @staticmethod
    def _remote(text: str | None, default_port: int, name: str) -> tuple[str, int] | None:
        if text is None:
            return ("127.0.0.1", default_port)
        if text.strip().lower() == "off":
            return None
        try:
            host, port = parse_address(text)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
        # Resolved once: sendto() with a host name would look it up for every datagram, in
        # the 1 kHz loop (a compose file names its services so).
        try:
            return socket.gethostbyname(host), port
        except OSError:
            raise ValueError(f"{name}: cannot resolve host {host!r}") from None

    @staticmethod
    def _assignment(text: str) -> tuple[str, float]:
        try:
            return parse_assignment(text, (*onboard_specs(), *NAV_PARAM_SPECS, *identity_specs(1),
                                           *wind_param_specs(Wind())))
        except ValueError as exc:
            raise ValueError(f"--set: {exc}") from None


def _read_key(path: Path | None) -> bytes | None:
    """The key of ``--signing-key FILE``; ValueError saying what is wrong with it."""
    if path is None:
        return None
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"--signing-key: cannot read {path}: {exc.strerror}") from None
    return parse_key(data, f"--signing-key {path}")


def default_state_dir(instance: int) -> Path:
    """Where instance N keeps its state by default (XDG's state directory)."""
    base = os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state"
    return Path(base) / "morphquad" / f"instance-{instance}"


def parse_home(text: str) -> tuple[float, float, float]:
    """``LAT,LON,ALT`` (degrees, m AMSL) -> (lat, lon, alt); ValueError naming ``--home``."""
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(f"--home {text!r} is not LAT,LON,ALT")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"--home {text!r}: not three numbers") from None
    if not (-85 <= lat <= 85 and -180 <= lon <= 180 and math.isfinite(alt)
            and -500 <= alt <= 9000):
        raise ValueError(f"--home {text!r} out of range (lat +-85, lon +-180, alt -500..9000 m)")
    return lat, lon, alt


def write_status(path: Path, status: dict) -> None:
    """The status file, replaced atomically: a reader sees the old object or the new one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(status) + "\n")
    os.replace(tmp, path)


#: What each link's start-up line tells a user to connect with, given (host, port) of its
#: telemetry.
_HOW_TO_CONNECT = {
    "gcs": "QGroundControl connects by itself; MAVProxy: mavproxy.py --master=udpin:{0}:{1}",
    "api": 'MAVSDK: add_any_connection("udpin://0.0.0.0:{1}"); pymavlink: '
           'mavutil.mavlink_connection("udpin:{0}:{1}")',
}


def _link_lines(ports: dict[str, UdpPort]) -> list[str]:
    lines = []
    for name, port in ports.items():
        host, remote = port.remote or ("-", 0)
        lhost, lport = port.local
        lines.append(f"MAVLink {name} link: telemetry to udp {host}:{remote}, listening on udp "
                     f"{lhost}:{lport} -- {_HOW_TO_CONNECT[name].format(host, remote)}")
    return lines


def run(args: argparse.Namespace) -> int:
    opts = _Options(args)
    if opts.error:
        print(f"morphquad sitl: {opts.error}", file=sys.stderr)
        return 2
    try:
        bus = state_bus.bus_from_args(args, opts.sysid, opts.instance)
    except state_bus.BusError as exc:
        print(f"morphquad sitl: {exc}", file=sys.stderr)
        return 2

    from sitl.offline import compile_kernels

    compile_kernels()  # load the compiled kernels before the clock starts
    warm_up_kernels()

    params, nav = ParamTable(onboard_specs()), nav_params()
    sim = mavlink_vehicle(opts.config, controller=args.controller, params=params, nav=nav,
                          home=opts.home, sysid=opts.sysid)
    plant, autopilot, commander, vehicle = sim.plant, sim.autopilot, sim.commander, sim.mavlink
    assert commander is not None and vehicle is not None
    for name, value in opts.settings:
        table = next(t for t in vehicle.params.tables if name in t)
        reason = table.set(name, value)
        if reason is not None:
            print(f"morphquad sitl: --set {reason}", file=sys.stderr)
            return 2
    signing = vehicle.signing
    try:
        given_key = _read_key(opts.signing_key_file)
        signing.keep_in(opts.key_store)
    except ValueError as exc:
        print(f"morphquad sitl: {exc}", file=sys.stderr)
        return 2
    has_key = given_key is not None or signing.key is not None
    exposure = exposure_refusal(opts.bind, () if bus is None else bus.options.listen,
                                has_key and signing.required(), opts.insecure)
    if exposure is not None:
        print(f"morphquad sitl: {exposure}", file=sys.stderr)
        return 2
    if given_key is not None:
        try:
            signing.set_key(given_key)
        except OSError as exc:
            print(f"morphquad sitl: cannot keep the signing key in {opts.key_store.path}: "
                  f"{exc.strerror}", file=sys.stderr)
            return 2
    speed = opts.speed
    endpoint = MavlinkEndpoint(vehicle, poll_every=MAX_SPEED_POLL_TICKS if speed is None
                               else 1 if speed <= 4 else 4)
    if speed is not None:  # the wall-clock heartbeat check at least every 64 ms of wall time
        endpoint.wall_check_every = max(1, min(64, int(64 * speed)))
    else:
        endpoint.wall_check_every = MAX_SPEED_WALL_CHECK_TICKS
    links: dict[str, UdpPort] = {}  #: link name -> its socket
    try:
        for name, profile, local, remote in (("gcs", GCS_PROFILE, opts.gcs_local, opts.gcs),
                                             ("api", API_PROFILE, opts.api_local, opts.api)):
            if remote is not None:
                links[name] = UdpPort((opts.bind, local), remote)
                endpoint.add(name, profile, links[name])
    except OSError as exc:
        for port in links.values():
            port.close()
        print(f"morphquad sitl: cannot bind the MAVLink sockets on {opts.bind}: {exc.strerror}"
              " (another instance? choose --instance, --gcs-local / --api-local)",
              file=sys.stderr)
        return 2

    pacer = Pacer(speed)
    loop = sim.loop
    loop.attachments.append(endpoint)
    stop = _Stop()
    old_handlers = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    code = 0
    status: dict = {}
    cpu_s = 0.0  #: CPU time of the process (all its threads) while the loop ran
    try:
        if bus is not None:
            try:
                bus.open()
            except state_bus.BusError as exc:
                print(f"morphquad sitl: {exc}", file=sys.stderr)
                return 2

            def timing() -> tuple[int, int, float, float, int]:
                return (int(pacer.last_lag_us), pacer.stats.overruns, pacer.last_step_us,
                        float(speed or 0.0), vehicle.rx_over_budget)

            sim.publish_on(bus, timing)
        batched: BatchedSitl | None = None
        speed_text = "max" if speed is None else f"{speed:g}x"
        if speed is None:
            why = BatchedSitl.why_not(sim)
            if why is None:
                batched = BatchedSitl(sim, endpoint, bus)
                speed_text += " (compiled stretches between the MAVLink and Zenoh services)"
            else:
                speed_text += f" (per tick: {why})"
        banner = [f"morphquad sitl: instance {opts.instance}, system id {opts.sysid}, speed "
                  f"{speed_text}, controller {autopilot.controller_name}, world "
                  f"{opts.config.world}, home "
                  f"{opts.home[0]:.6f},{opts.home[1]:.6f},{opts.home[2]:.1f}",
                  *_link_lines(links)]
        if bus is not None:
            where = ", ".join(bus.options.listen or bus.options.connect)
            banner.append(f"Zenoh state bus: {bus.options.mode} on {where}, keys "
                          f"morphquad/{opts.sysid}/<topic>")
        if vehicle.signing.key is not None:
            banner.append("MAVLink signing: on, unsigned frames "
                          + ("refused" if vehicle.signing.required() else "accepted")
                          + f" (MAV_SIGN_CFG); key in {opts.key_store.path}")
        for line in banner:
            print(line, flush=True)
        status = {
            "state": "running", "pid": os.getpid(), "sysid": opts.sysid,
            "instance": opts.instance, "speed": speed, "controller": autopilot.controller_name,
            "world": opts.config.world, "home": list(opts.home),
            "mavlink": {name: {"local": list(port.local),
                               "remote": list(port.remote) if port.remote else None}
                        for name, port in links.items()},
            "zenoh": None if bus is None else {"mode": bus.options.mode,
                                               "listen": list(bus.options.listen),
                                               "connect": list(bus.options.connect)},
            "banner": banner,
        }
        if opts.status_file is not None:
            write_status(opts.status_file, status)
        cpu0 = time.process_time()
        code = _fly(loop, plant, commander, vehicle, endpoint, pacer, stop, opts, batched)
        cpu_s = time.process_time() - cpu0
        pacer.finish(loop.t_us)  # the loop's time, not the seconds closing the session takes
    finally:
        for s, h in old_handlers.items():
            signal.signal(s, h)
        endpoint.close()
        if bus is not None:
            bus.close()
        try:
            vehicle.signing.persist()
        except OSError as exc:
            print(f"morphquad sitl: cannot keep the signing timestamp: {exc}", file=sys.stderr)
    st = pacer.stats
    p50, p99, mx = pacer.lag_percentiles()
    rtf = st.sim_s / st.wall_s if st.wall_s > 0 else 0.0
    why = f"signal {stop.signal}" if stop.signal else "end of --duration" if code == 0 else \
        "errors"
    rx = sum(lk.stats.rx_messages for lk in vehicle.links)
    dropped = sum(lk.stats.rx_dropped for lk in vehicle.links)
    over = vehicle.rx_over_budget
    refused: dict[str, int] = {}
    for lk in vehicle.links:
        for reason, n in lk.stats.refused.items():
            refused[reason] = refused.get(reason, 0) + n
    refused_text = ", ".join(f"{r} {n}" for r, n in sorted(refused.items())) or "0"
    print(f"morphquad sitl: stopped ({why}) after {st.sim_s:.1f} s simulated in "
          f"{st.wall_s:.1f} s ({rtf:.1f}x); lag p50 {p50:.0f} us, p99 {p99:.0f} us, max "
          f"{mx:.0f} us; overruns {st.overruns} ({st.ticks_lost} ticks lost); MAVLink in "
          f"{rx} messages, dropped {dropped}, refused by signing {refused_text}, "
          f"{over} over the flood budget", flush=True)
    if opts.status_file is not None and status:
        summary = {"why": why, "exit_code": code, "sim_s": st.sim_s, "wall_s": st.wall_s,
                   "real_time_factor": rtf, "lag_p50_us": p50, "lag_p99_us": p99,
                   "lag_max_us": mx, "overruns": st.overruns, "ticks_lost": st.ticks_lost,
                   "mavlink_rx_messages": rx, "mavlink_rx_dropped": dropped,
                   "mavlink_rx_refused": refused, "mavlink_rx_over_budget": over,
                   "cpu_s": cpu_s}
        write_status(opts.status_file, {**status, "state": "stopped", "summary": summary})
    return code


#: The loop runs in chunks of this much simulated time between its housekeeping (signals,
#: crash check, speed measurement, load) [us]; a multiple of the --speed max polls, so that
#: a chunk's end does not cut a compiled stretch in two.
CHUNK_US = 20_000


def _fly(loop: SimLoop, plant: Plant, commander: Commander, vehicle: MavlinkVehicle,
         endpoint: MavlinkEndpoint, pacer: Pacer, stop: _Stop, opts: _Options,
         batched: BatchedSitl | None = None) -> int:
    speed = opts.speed
    vehicle.time_scale = speed if speed is not None else MAX_SPEED_GUESS
    end_us = opts.duration_us or None
    set_timer_slack_ns(1)
    gc.collect()
    gc.freeze()  # a full collection of the start-up objects would stall the loop ~15 ms
    errors = 0
    next_check = time.monotonic() + 0.25
    next_persist = time.monotonic() + SIGNING_PERSIST_S
    busy_wall = 0.0
    pacer.start(loop.t_us)
    window_t0 = time.perf_counter()
    tick, wait, clock = loop.tick, pacer.wait, time.perf_counter
    while not stop.requested:
        if end_us is not None and loop.t_us >= end_us:
            break
        chunk_end = (loop.t_us // CHUNK_US + 1) * CHUNK_US
        if end_us is not None:
            chunk_end = min(chunk_end, end_us)
        try:
            if speed is None:  # unpaced: nothing but ticks
                chunk_start = loop.t_us
                if batched is not None:
                    batched.run_to(chunk_end)
                while loop.t_us < chunk_end:
                    tick()
                pacer.note(loop.t_us, (loop.t_us - chunk_start) // 1000)
            else:
                while loop.t_us < chunk_end:
                    t0 = clock()
                    tick()
                    step = clock() - t0
                    busy_wall += step
                    pacer.last_step_us = step * 1e6
                    wait(loop.t_us)
            errors = 0
        except Exception:  # noqa: BLE001 - the loop reports and keeps the vehicle alive
            errors += 1
            if errors <= 3:
                traceback.print_exc()
            if errors >= MAX_ERRORS_IN_A_ROW:
                print("morphquad sitl: the loop keeps failing, stopping", file=sys.stderr)
                return 1
            loop.t_us += 1000
        now = time.monotonic()
        if now >= next_check:
            next_check = now + 0.25
            if speed is None:
                vehicle.time_scale = max(1.0, MAX_SPEED_MARGIN * pacer.measured_speed)
                vehicle.load_permille = 1000
            else:
                elapsed = clock() - window_t0
                vehicle.load_permille = int(1000 * busy_wall / elapsed) if elapsed > 0 else 0
            busy_wall, window_t0 = 0.0, clock()
            endpoint.expire_peers()
            if now >= next_persist:
                next_persist = now + SIGNING_PERSIST_S
                try:
                    vehicle.signing.persist()
                except OSError:
                    pass  # kept at the stop; the spec asks for at least once a minute
    return 0


__all__ = ["add_arguments", "run"]
