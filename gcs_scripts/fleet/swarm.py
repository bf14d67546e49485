"""``morphquad swarm``: several vehicles on one machine, started in a formation, stopped together.

    morphquad swarm --count K [--formation line|grid] [--spacing M] [--speed 1|N|max]
                    [--controller NAME] [--duration S] [--first-instance N] ...

Starts K ``morphquad sitl`` processes, instances N..N+K-1 (system ids N+1..N+K). Each starts
at its own slot of the formation: its ``--home`` is the first vehicle's home moved east (and,
in a grid, north) by ``--spacing`` metres per slot. The SITL has no other start-position
option, and a home per vehicle is also what PX4 multi-vehicle setups give QGroundControl: every
vehicle appears at its own place on the map, and each one's local frame starts at zero.

All vehicles send ground-station telemetry to one port (127.0.0.1:14550), so one
QGroundControl shows them all, told apart by system id; each has its own API port
(14540+instance, for MAVSDK and scripts), its own local UDP ports and its own Zenoh endpoint,
by the instance rule of ``autopilot.wire``.

The swarm prints one line per vehicle once all are up, then what the vehicles print (prefixed
with their system id). It stops them all — SIGTERM, then SIGKILL after ``--stop-timeout`` —
on Ctrl-C or SIGTERM, at the end of ``--duration``, or as soon as one of them ends by itself
(it says which one and why). The vehicles also get SIGTERM from the kernel if the swarm
itself is killed outright (Linux), so none is left behind.
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.controllers import GAIN_PRESETS, controller_names, describe
from autopilot.frames import TangentPlane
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
from gcs_scripts.fleet.spawn import Sitl
from sitl.pacing import parse_speed
from sitl.process import parse_home
from sitl.udp import parse_address
from sitl.worlds import WORLDS

FORMATIONS = ("line", "grid")
#: CPU share of one vehicle at --speed 1 on the 2-core reference machine (26-36 %,
#: performance-notes.md); used only to warn that a swarm will not keep real time.
CORES_PER_VEHICLE = 0.35
#: Lines of each vehicle's output kept to say why it ended.
TAIL_LINES = 12
#: How often the swarm looks whether a vehicle came up or ended [s].
WATCH_INTERVAL_S = 0.1


class SwarmError(Exception):
    """A bad option or a vehicle that cannot start; the message says what to change."""


# --- the formation ---------------------------------------------------------------------------


def formation_offsets(count: int, spacing: float, formation: str = "line"
                      ) -> list[tuple[float, float]]:
    """(east, north) offset in metres of each slot from the first one. ``line``: one row
    eastwards; ``grid``: rows of ceil(sqrt(count)) eastwards, the rows stepping north."""
    if formation not in FORMATIONS:
        raise SwarmError(f"formation {formation!r} unknown (choose from {', '.join(FORMATIONS)})")
    columns = count if formation == "line" else math.ceil(math.sqrt(count))
    return [((i % columns) * spacing, (i // columns) * spacing) for i in range(count)]


def slot_homes(home: tuple[float, float, float], offsets: Sequence[tuple[float, float]]
               ) -> list[tuple[float, float, float]]:
    """The home (lat, lon, alt) of each slot: ``home`` moved by its offset on the tangent plane
    around ``home`` (the projection the vehicles themselves use)."""
    plane = TangentPlane(*home)
    return [plane.to_global(east, north, 0.0) for east, north in offsets]


# --- what each vehicle is started with -------------------------------------------------------


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle of the swarm: its identity, place, addresses and command line."""

    index: int  #: slot in the formation, 0..K-1
    instance: int
    home: tuple[float, float, float]
    offset: tuple[float, float]  #: (east, north) m from the first vehicle
    gcs: tuple[str, int] | None  #: where its ground-station telemetry goes
    api: tuple[str, int] | None  #: where its API telemetry goes
    zenoh: str | None  #: the endpoint its Zenoh session listens on (None: no bus)
    argv: tuple[str, ...]  #: the ``morphquad sitl`` arguments

    @property
    def sysid(self) -> int:
        return sysid_of_instance(self.instance)

    @property
    def label(self) -> str:
        return f"vehicle {self.sysid}"


def _parse_home(text: str | None) -> tuple[float, float, float]:
    if text is None:
        return DEFAULT_HOME
    try:
        return parse_home(text)
    except ValueError as exc:
        raise SwarmError(str(exc)) from None


def _parse_remote(text: str, name: str) -> tuple[str, int] | None:
    if text.strip().lower() == "off":
        return None
    try:
        return parse_address(text)
    except ValueError as exc:
        raise SwarmError(f"{name}: {exc}") from None


def plan(args: argparse.Namespace) -> list[VehicleSpec]:
    """The vehicles the options ask for; ``SwarmError`` names the option that is wrong."""
    count, first = args.count, args.first_instance
    if count < 1:
        raise SwarmError(f"--count {count}: at least one vehicle")
    if first < 0 or first + count - 1 > MAX_INSTANCE:
        raise SwarmError(f"--first-instance {first} with --count {count}: instances must stay "
                         f"within 0..{MAX_INSTANCE} (system ids 1..{MAX_INSTANCE + 1})")
    if not (math.isfinite(args.spacing) and 0 < args.spacing <= 10_000):
        raise SwarmError(f"--spacing {args.spacing}: must be > 0 and at most 10000 m")
    try:
        speed = parse_speed(args.speed)
    except ValueError as exc:
        raise SwarmError(f"--speed: {exc}") from None
    if not (math.isfinite(args.duration) and args.duration >= 0):
        raise SwarmError("--duration must be >= 0")
    for name in ("ready_timeout", "stop_timeout"):
        if not getattr(args, name) > 0:
            raise SwarmError(f"--{name.replace('_', '-')} must be > 0")
    gcs = _parse_remote(args.gcs, "--gcs")
    api = _parse_remote(args.api, "--api")
    if api is not None and api[1] + count - 1 > 65535:
        raise SwarmError(f"--api {args.api}: port + {count - 1} exceeds 65535")
    zenoh_base = args.zenoh_port
    if zenoh_base is not None and not 1 <= zenoh_base <= 65535 - (count - 1):
        raise SwarmError(f"--zenoh-port {zenoh_base}: port + {count - 1} must be within 1..65535")
    if args.zenoh_mode == "client" and not args.zenoh_connect:
        raise SwarmError("--zenoh-mode client needs --zenoh-connect ENDPOINT (the router)")
    for instance in range(first, first + count):
        for base in (GCS_LOCAL_BASE, API_LOCAL_BASE):
            if args.local_ports == "default" and base + instance > 65535:
                raise SwarmError(f"instance {instance}: local port {base + instance} > 65535")
    home0 = _parse_home(args.home)
    offsets = formation_offsets(count, args.spacing, args.formation)
    homes = slot_homes(home0, offsets)

    common = ["--speed", "max" if speed is None else f"{speed:g}", "--bind", args.bind]
    if args.controller:
        common += ["--controller", args.controller]
    if args.duration:
        common += ["--duration", f"{args.duration:g}"]
    if args.world:
        common += ["--world", args.world]
    if args.gains:
        common += ["--gains", args.gains]
    if args.params:
        common += ["--params", args.params]
    for assignment in args.set:
        common += ["--set", assignment]
    if args.signing_key:
        common += ["--signing-key", str(args.signing_key)]
    if args.insecure:
        common.append("--insecure")
    common += ["--gcs", "off" if gcs is None else f"{gcs[0]}:{gcs[1]}"]
    if args.local_ports == "any":
        common += ["--gcs-local", "0", "--api-local", "0"]
    if args.no_zenoh:
        common.append("--no-zenoh")
    else:
        common += ["--zenoh-mode", args.zenoh_mode]
        for endpoint in args.zenoh_connect or ():
            common += ["--zenoh-connect", endpoint]

    specs = []
    for index, (home, offset) in enumerate(zip(homes, offsets, strict=True)):
        instance = first + index
        my_api = None if api is None else (api[0], api[1] + index)
        argv = ["--instance", str(instance), "--home",
                f"{home[0]:.7f},{home[1]:.7f},{home[2]:.1f}", *common,
                "--api", "off" if my_api is None else f"{my_api[0]}:{my_api[1]}"]
        zenoh = None
        if not args.no_zenoh and args.zenoh_mode != "client":
            port = ZENOH_PORT_BASE + instance if zenoh_base is None else zenoh_base + index
            zenoh = f"tcp/127.0.0.1:{port}"
            argv += ["--zenoh-listen", zenoh]
        specs.append(VehicleSpec(index, instance, home, offset, gcs, my_api, zenoh, tuple(argv)))
    return specs


# --- the running vehicles --------------------------------------------------------------------


@dataclass
class RunningVehicle:
    """A started ``morphquad sitl`` and what it printed after it came up."""

    spec: VehicleSpec
    sitl: Sitl
    tail: collections.deque  #: its last lines, start-up lines left out

    @property
    def pid(self) -> int:
        return self.sitl.pid

    @property
    def up(self) -> bool:
        return self.sitl.ready.is_set()

    @property
    def ended(self) -> bool:
        return self.sitl.ended.is_set()

    def why_ended(self) -> str:
        return self.sitl.why_ended()


class Swarm:
    """K vehicles as child processes: start, wait until all are up, watch, stop."""

    def __init__(self, specs: Sequence[VehicleSpec], *, verbose: bool = False,
                 out=None) -> None:
        self.specs = list(specs)
        self.vehicles: list[RunningVehicle] = []
        self.verbose = verbose
        self.out = out if out is not None else sys.stdout
        self._print_lock = threading.Lock()
        self.changed = threading.Event()  #: set on a stop request (wakes the watcher)

    def say(self, text: str) -> None:
        with self._print_lock:
            try:
                print(text, file=self.out, flush=True)
            except (OSError, ValueError):  # output closed (| head): keep watching the vehicles
                pass

    # lifetime

    def start(self) -> None:
        """Start every vehicle (all at once: each spends its first second loading its compiled
        kernels, and they do that in parallel)."""
        cwd = os.getcwd()
        for spec in self.specs:
            tail: collections.deque[str] = collections.deque(maxlen=TAIL_LINES)
            sitl = Sitl(spec.argv, on_line=self._line_printer(spec, tail),
                        keep_lines=TAIL_LINES, cwd=cwd, own_group=True, die_with_parent=True,
                        read=False)
            self.vehicles.append(RunningVehicle(spec, sitl, tail))
        for vehicle in self.vehicles:  # readers only after every fork
            vehicle.sitl.start_reading()

    def _line_printer(self, spec: VehicleSpec, tail: collections.deque):  # noqa: ANN202
        """Prints a vehicle's lines with its system id (its start-up lines with ``-v`` only);
        keeps the others in ``tail``."""
        prefix = f"[{spec.sysid}] "

        def on_line(line: str, banner: bool) -> None:
            if not banner:
                tail.append(line)
            if self.verbose or not banner:
                self.say(prefix + line)

        return on_line

    @staticmethod
    def _ended_normally(v: RunningVehicle, duration_set: bool) -> bool:
        """Came up and then reached the end of its --duration (a short one, at --speed max,
        ends a vehicle before the slowest of the others is even up)."""
        return duration_set and v.up and v.sitl.process.returncode == 0

    def _pause(self, seconds: float) -> None:
        self.changed.wait(seconds)
        self.changed.clear()

    def wait_ready(self, timeout_s: float, stop: threading.Event, duration_set: bool = False
                   ) -> RunningVehicle | None:
        """Wait until every vehicle is up; the first vehicle that ended instead (or None).
        Raises ``SwarmError`` after ``timeout_s``; returns early (None) once ``stop`` is set."""
        deadline = time.monotonic() + timeout_s
        while not stop.is_set():
            for v in self.vehicles:
                if v.ended and not self._ended_normally(v, duration_set):
                    return v
            if all(v.up for v in self.vehicles):
                return None
            left = deadline - time.monotonic()
            if left <= 0:
                slow = [v.spec.label for v in self.vehicles if not v.up]
                raise SwarmError(f"{', '.join(slow)} not up after {timeout_s:g} s "
                                 "(--ready-timeout)")
            self._pause(min(left, WATCH_INTERVAL_S))
        return None

    def watch(self, stop: threading.Event, duration_set: bool) -> RunningVehicle | None:
        """Until ``stop`` is set or a vehicle ends: the vehicle that ended by itself, or None
        (stop requested, or with ``--duration`` every vehicle came to its end normally)."""
        while not stop.is_set():
            ended = [v for v in self.vehicles if v.ended]
            for v in ended:
                if not self._ended_normally(v, duration_set):
                    return v
            if len(ended) == len(self.vehicles):
                return None
            self._pause(WATCH_INTERVAL_S)
        return None

    def stop(self, timeout_s: float, force: threading.Event | None = None) -> None:
        """SIGTERM every vehicle still running, wait up to ``timeout_s`` for them all, then
        SIGKILL the rest (at once if ``force`` gets set: a second Ctrl-C)."""
        for v in self.vehicles:
            if v.sitl.process.poll() is None:
                try:
                    v.sitl.process.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout_s
        for v in self.vehicles:
            while v.sitl.process.poll() is None and time.monotonic() < deadline:
                if force is not None and force.is_set():
                    break
                v.sitl.ended.wait(0.1)
        for v in self.vehicles:
            if v.sitl.process.poll() is None:
                self.say(f"morphquad swarm: {v.spec.label} (pid {v.pid}) did not stop within "
                         f"{timeout_s:g} s: SIGKILL")
                v.sitl.process.kill()
        for v in self.vehicles:
            v.sitl.process.wait()
            v.sitl.ended.wait(2.0)  # the last lines (each vehicle's summary) are printed

    # reports

    def describe(self, v: RunningVehicle) -> str:
        s = v.spec
        lat, lon, alt = s.home
        where = "first slot" if s.index == 0 else \
            f"{s.offset[0]:g} m east, {s.offset[1]:g} m north of the first"
        parts = [f"{s.label}: system id {s.sysid}, pid {v.pid}",
                 f"home {lat:.7f},{lon:.7f},{alt:.1f} ({where})"]
        if s.api is not None:
            local = v.sitl.local_port("api")
            parts.append(f"API udp {s.api[0]}:{s.api[1]}"
                         + (f" (vehicle listens on {local})" if local else ""))
        if s.gcs is not None:
            parts.append(f"GCS link from udp port {v.sitl.local_port('gcs')}")
        if s.zenoh is not None:
            parts.append(f"Zenoh {s.zenoh}")
        if "--no-zenoh" not in s.argv:
            parts.append(f"keys morphquad/{s.sysid}/<topic>")
        return ", ".join(parts)

    def report_end(self, v: RunningVehicle) -> None:
        """Say which vehicle ended, how, and what it printed last (after its start-up lines,
        which say nothing about why)."""
        why = v.why_ended() if v.up else f"did not start: {v.why_ended()}"
        if v.sitl.process.returncode == -signal.SIGKILL:
            why += " (not by the swarm: out of memory, or killed from outside?)"
        lines = list(v.tail)
        head = f"morphquad swarm: {v.spec.label} (system id {v.spec.sysid}, pid {v.pid}) {why}"
        if not lines:
            self.say(head + "; it printed nothing more")
            return
        self.say(head + "; its last lines:")
        for line in lines[-4:]:
            self.say(f"    {line}")


# --- the command -----------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Start K vehicles (morphquad sitl, instances N..N+K-1, system ids N+1..N+K) in a "
        f"formation of start positions; one QGroundControl on udp {GCS_REMOTE_PORT} shows them "
        "all. Ctrl-C stops them all.")
    parser.add_argument("--count", type=int, required=True, metavar="K",
                        help="number of vehicles")
    parser.add_argument("--formation", choices=FORMATIONS, default="line",
                        help="line: one row eastwards (default); grid: rows of ceil(sqrt(K)) "
                             "eastwards, stepping north")
    parser.add_argument("--spacing", type=float, default=3.0, metavar="M",
                        help="metres between neighbouring start positions (default 3)")
    parser.add_argument("--home", default=None, metavar="LAT,LON,ALT",
                        help="start position (home) of the first vehicle; the others are offset "
                             f"from it (default {','.join(str(v) for v in DEFAULT_HOME)})")
    parser.add_argument("--first-instance", type=int, default=0, metavar="N",
                        help="instance of the first vehicle (default 0: system ids 1..K); give "
                             "each machine its own range when swarms share a router")
    parser.add_argument("--speed", default="1", metavar="1|N|max",
                        help="simulated time per wall time of every vehicle (default 1)")
    parser.add_argument("--controller", choices=controller_names(), default=None,
                        help=f"controller of every vehicle: {describe()} (default: the "
                             "CTL_TYPE parameter)")
    parser.add_argument("--duration", type=float, default=0.0, metavar="S",
                        help="stop after S simulated seconds (default 0: until stopped)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="on-board parameter of every vehicle at boot, repeatable")
    parser.add_argument("--world", choices=WORLDS, default=None,
                        help="simulated world of every vehicle (morphquad sitl --world; "
                             "default: sitl's, the --params file's world, else realistic)")
    parser.add_argument("--gains", choices=GAIN_PRESETS, default=None,
                        help="gain preset of every vehicle (morphquad sitl --gains; default: "
                             "the world's)")
    parser.add_argument("--params", default=None, metavar="FILE",
                        help="TOML file overriding the simulated world of every vehicle")
    g = parser.add_argument_group("addresses")
    g.add_argument("--gcs", default=f"127.0.0.1:{GCS_REMOTE_PORT}", metavar="HOST:PORT",
                   help="where every vehicle sends ground-station telemetry (default "
                        f"127.0.0.1:{GCS_REMOTE_PORT}, QGroundControl's port); 'off' for none")
    g.add_argument("--api", default=f"127.0.0.1:{API_REMOTE_BASE}", metavar="HOST:PORT",
                   help="API telemetry of the first vehicle; vehicle i gets PORT+i (default "
                        f"127.0.0.1:{API_REMOTE_BASE}); 'off' for none")
    g.add_argument("--local-ports", choices=("default", "any"), default="default",
                   help=f"the vehicles' own UDP ports: default {GCS_LOCAL_BASE}+N and "
                        f"{API_LOCAL_BASE}+N (PX4's), or any free ones")
    g.add_argument("--bind", default="127.0.0.1", metavar="HOST",
                   help="address the vehicles' MAVLink sockets bind to (default loopback; "
                        "beyond it needs --signing-key or --insecure)")
    g.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key of every vehicle (morphquad sitl --signing-key)")
    g.add_argument("--insecure", action="store_true",
                   help="let a non-loopback --bind go without signing (morphquad sitl "
                        "--insecure)")
    z = parser.add_argument_group("Zenoh state bus")
    z.add_argument("--zenoh-port", type=int, default=None, metavar="PORT",
                   help="vehicle i listens on tcp/127.0.0.1:PORT+i (default "
                        f"{ZENOH_PORT_BASE}+instance)")
    z.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT",
                   help="a router (or peer) every vehicle joins, repeatable, e.g. "
                        f"tcp/192.168.1.10:{ZENOH_PORT_BASE}")
    z.add_argument("--zenoh-mode", choices=("peer", "client"), default="peer",
                   help="session mode of every vehicle (default peer; client: through the "
                        "router only, no endpoint of its own)")
    z.add_argument("--no-zenoh", action="store_true", help="no state bus")
    t = parser.add_argument_group("supervision")
    t.add_argument("--ready-timeout", type=float, default=120.0, metavar="S",
                   help="give up if the vehicles are not all up after S seconds (default 120)")
    t.add_argument("--stop-timeout", type=float, default=10.0, metavar="S",
                   help="SIGKILL a vehicle that has not stopped S seconds after SIGTERM "
                        "(default 10)")
    t.add_argument("-v", "--verbose", action="store_true",
                   help="also print the vehicles' start-up lines")


def _summary(specs: Sequence[VehicleSpec], args: argparse.Namespace) -> str:
    k = len(specs)
    ids = f"{specs[0].sysid}" if k == 1 else f"{specs[0].sysid}-{specs[-1].sysid}"
    shape = "a line" if args.formation == "line" or k == 1 else "a grid"
    text = (f"morphquad swarm: {k} vehicle{'s' if k > 1 else ''} (system ids {ids}) in {shape} "
            f"{args.spacing:g} m apart, speed {args.speed}")
    gcs = specs[0].gcs
    if gcs is not None:
        text += (f"; ground-station telemetry of all to udp {gcs[0]}:{gcs[1]} (one "
                 "QGroundControl shows them all)")
    return text + "; Ctrl-C stops them all"


def run(args: argparse.Namespace) -> int:
    try:
        specs = plan(args)
    except SwarmError as exc:
        print(f"morphquad swarm: {exc}", file=sys.stderr)
        return 2
    swarm = Swarm(specs, verbose=args.verbose)
    stop, force = threading.Event(), threading.Event()
    signals: list[int] = []

    def on_signal(signum: int, _frame: object) -> None:
        signals.append(signum)
        if stop.is_set():
            force.set()  # a second Ctrl-C: no more waiting
        stop.set()
        swarm.changed.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    code = 0
    try:
        cores = os.cpu_count() or 1
        speed = parse_speed(args.speed)  # checked by plan()
        need = len(specs) * CORES_PER_VEHICLE * (speed or 0.0)
        if need > cores:
            swarm.say(f"morphquad swarm: note: {len(specs)} vehicles at {speed:g}x need about "
                      f"{need:.1f} cores, this machine has {cores}: they will lag behind the "
                      "wall clock (each reports its lag and overruns when it stops)")
        swarm.start()
        try:
            dead = swarm.wait_ready(args.ready_timeout, stop, duration_set=args.duration > 0)
        except SwarmError as exc:
            swarm.say(f"morphquad swarm: {exc}; stopping them all")
            return 1
        if dead is not None:
            swarm.report_end(dead)
            swarm.say("morphquad swarm: stopping the others")
            return 1
        if not stop.is_set():
            swarm.say(_summary(specs, args))
            for v in swarm.vehicles:
                swarm.say(swarm.describe(v))
            dead = swarm.watch(stop, duration_set=args.duration > 0)
            if dead is not None:
                swarm.report_end(dead)
                swarm.say("morphquad swarm: stopping the others")
                code = 1
    finally:
        if signals:
            swarm.say(f"morphquad swarm: signal {signals[0]}, stopping {len(swarm.vehicles)} "
                      "vehicles")
        swarm.stop(args.stop_timeout, force)
        for s, h in old.items():
            signal.signal(s, h)
        if swarm.vehicles:
            outcome = ", ".join(f"{v.spec.label} (pid {v.pid}) {v.why_ended()}"
                                for v in swarm.vehicles)
            swarm.say(f"morphquad swarm: all stopped ({outcome})")
    return code


__all__ = ["Swarm", "SwarmError", "VehicleSpec", "add_arguments", "formation_offsets", "plan",
           "run", "slot_homes"]
