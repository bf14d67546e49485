"""``morphquad view``: the live 3-D view of vehicles on the Zenoh bus, in Rerun's viewer.

It joins the bus as any ground tool does (loopback tcp, scouting off; ``--connect`` another
endpoint), takes the samples of every vehicle it hears (``--sysid N`` to pick, repeatable),
decodes them with the schema each vehicle serves and hands them to ``rerun_log.VehicleLog``,
one recording for all vehicles. The viewer is spawned on loopback unless a viewer already
listens on ``--viewer-port``; ``--save FILE.rrd`` records as well (``--no-spawn-viewer``:
only records). Stops on Ctrl-C, SIGTERM or ``--duration``, leaving the bus on every path.

Decimation: 1 kHz in, the 3-D scene at 50 Hz, the time series at 100 Hz (rerun_log).
"""

from __future__ import annotations

import argparse
import collections
import math
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from autopilot import wire
from gcs_scripts.link.zenoh_config import (
    ClientOptions,
    add_zenoh_arguments,
    open_session,
    options_from_args,
)
from gcs_scripts.runs.capture import CaptureError, fetch_schema
from gcs_scripts.runs.rundir import RunDirError, check_schema
from gcs_scripts.signals import stop_signals
from sitl.bus import BusError

DEFAULT_VIEWER_PORT = 9876  #: Rerun's own default
#: How often the samples that arrived are decoded and logged (the view's latency).
DRAIN_INTERVAL_S = 0.1
#: Topics in the order the vehicle log takes them (the state needs the reference first).
_TOPICS = ("reference", "state", "control", "event")
#: The live view draws the last minute of the path.
TRAIL_S = 60.0


class ViewError(Exception):
    """The view cannot start; the message says what to check."""


class LiveView:
    """Subscribes to ``morphquad/<sysid>/*`` of the vehicles in ``sysids`` (None: every vehicle
    heard) and logs what arrives into the Rerun recording ``rec``, every ``DRAIN_INTERVAL_S``.
    ``run(duration_s)`` until ``request_stop()`` or the duration; ``close()`` leaves the bus."""

    def __init__(self, rec: object, options: ClientOptions, sysids: Iterable[int] | None = None,
                 *, schema_timeout_s: float = 10.0, out: object = None) -> None:
        self.rec = rec
        self.options = options
        self.sysids = None if sysids is None else frozenset(sysids)
        self.schema_timeout_s = schema_timeout_s
        self.out = out  #: where to say what happens (None: quiet)
        self._stop = threading.Event()
        self._inbox: collections.deque = collections.deque()
        self._schema_puts: dict[int, list[bytes]] = collections.defaultdict(list)
        self._dtypes: dict[int, dict[str, np.dtype]] = {}
        self._refused: set[int] = set()
        self._logs: dict[int, object] = {}
        self.samples: collections.Counter = collections.Counter()  #: records logged per topic
        self._session = None
        self._vehicle_log: type = object

    def _on_sample(self, sample: object) -> None:
        parts = str(sample.key_expr).split("/")  # type: ignore[attr-defined]
        if len(parts) != 3 or parts[0] != wire.KEY_PREFIX or not parts[1].isdigit():
            return
        sysid, topic = int(parts[1]), parts[2]
        if topic == wire.SCHEMA_TOPIC:
            self._schema_puts[sysid].append(sample.payload.to_bytes())  # type: ignore[attr-defined]
        else:
            self._inbox.append((sysid, topic, sample.payload.to_bytes()))  # type: ignore[attr-defined]

    def start(self) -> LiveView:
        # the drawing code (and the tables it reads at import) is loaded before the samples
        # flow: a callback starved meanwhile would make the vehicle drop samples
        from gcs_scripts.analysis.rerun_log import VehicleLog

        self._vehicle_log = VehicleLog
        try:
            self._session = open_session(self.options, timeout_s=self.schema_timeout_s)
        except BusError as exc:
            raise ViewError(str(exc)) from None
        keys = ([f"{wire.KEY_PREFIX}/*/*"] if self.sysids is None
                else [f"{wire.KEY_PREFIX}/{n}/*" for n in sorted(self.sysids)])
        for key in keys:
            self._session.declare_subscriber(key, self._on_sample)
        return self

    def request_stop(self) -> None:
        """Ask the view to end (safe from a signal handler)."""
        self._stop.set()

    def run(self, duration_s: float | None = None) -> None:
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop.is_set():
            wait = DRAIN_INTERVAL_S
            if deadline is not None:
                wait = min(wait, deadline - time.monotonic())
                if wait <= 0:
                    break
            if self._stop.wait(wait):
                break
            self.drain()

    def close(self) -> None:
        """Leave the bus, then log what had arrived."""
        session, self._session = self._session, None
        if session is not None:
            session.close()  # returns once no callback runs any more
            self.drain()

    # --- decoding -------------------------------------------------------------------------------

    def drain(self) -> None:
        batches: dict[int, dict[str, list[bytes]]] = collections.defaultdict(
            lambda: collections.defaultdict(list))
        while True:
            try:
                sysid, topic, payload = self._inbox.popleft()
            except IndexError:
                break
            batches[sysid][topic].append(payload)
        for sysid, topics in batches.items():
            dtypes = self._vehicle(sysid)
            if dtypes is None:
                continue
            log = self._logs[sysid]
            for topic in _TOPICS:
                dt = dtypes.get(topic)
                payloads = topics.get(topic)
                if dt is None or not payloads:
                    continue
                whole = [p for p in payloads if p and len(p) % dt.itemsize == 0]
                records = np.frombuffer(b"".join(whole), dtype=dt)
                getattr(log, topic)(records)
                self.samples[topic] += records.size

    def _vehicle(self, sysid: int) -> dict[str, np.dtype] | None:
        """The record layouts of a vehicle first heard now (its schema asked for), None if it
        serves none this view can read (said once)."""
        if sysid in self._dtypes:
            return self._dtypes[sysid]
        if sysid in self._refused or self._session is None:
            return None
        try:
            schema = fetch_schema(self._session, sysid, self.schema_timeout_s, self._stop,
                                  self._schema_puts[sysid])
            dtypes = check_schema(schema, f"the schema of vehicle {sysid}")
        except (CaptureError, RunDirError) as exc:
            self._refused.add(sysid)
            self._say(f"view: vehicle {sysid} left out: {exc}")
            return None
        self._dtypes[sysid] = dtypes
        self._logs[sysid] = self._vehicle_log(self.rec, sysid, trail_s=TRAIL_S)
        self._say(f"view: vehicle {sysid} joined")
        return dtypes

    def _say(self, line: str) -> None:
        if self.out is not None:
            print(line, file=self.out, flush=True)  # type: ignore[call-overload]


# --- the viewer process ---------------------------------------------------------------------------


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def viewer_command(port: int) -> list[str]:
    """The Rerun viewer of the installed wheel, serving its SDK port on loopback only."""
    return [sys.executable, "-m", "rerun_cli", "--bind", "127.0.0.1", "--port", str(port),
            "--hide-welcome-screen", "--expect-data-soon"]


def spawn_viewer(port: int, timeout_s: float = 20.0,
                 command: list[str] | None = None) -> subprocess.Popen | None:
    """Start the viewer (``command``, default ``viewer_command(port)``), analytics off, unless
    one already listens on ``port``; it stays open when the view ends (its own session: a
    Ctrl-C of the view does not close it). Returns the process started, or None if a viewer
    was there."""
    from gcs_scripts.analysis.rerun_log import analytics_off_environment

    if _listening(port):
        return None
    process = subprocess.Popen(command or viewer_command(port), env=analytics_off_environment(),
                               stdin=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + timeout_s
    while not _listening(port):
        if process.poll() is not None:
            raise ViewError(f"the Rerun viewer ended at once (exit {process.returncode}): is "
                            "there a display? Record with --save FILE.rrd --no-spawn-viewer "
                            "and open the file elsewhere")
        if time.monotonic() > deadline:
            process.terminate()
            raise ViewError(f"the Rerun viewer did not listen on 127.0.0.1:{port} "
                            f"within {timeout_s:g} s")
        time.sleep(0.1)
    return process


def viewer_url(port: int) -> str:
    return f"rerun+http://127.0.0.1:{port}/proxy"


# --- the subcommand -------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sysid", type=int, action="append", metavar="N",
                        help="vehicle to show, repeatable (default: every vehicle heard)")
    parser.add_argument("--connect", action="append", dest="zenoh_connect", metavar="ENDPOINT",
                        help="the same as --zenoh-connect: the endpoint of the vehicle or router "
                        "to join (default: each --sysid's own, else "
                        f"tcp/127.0.0.1:{wire.ZENOH_PORT_BASE})")
    parser.add_argument("--save", metavar="FILE.rrd", help="record the view into FILE.rrd too")
    parser.add_argument("--no-spawn-viewer", action="store_true",
                        help="do not open the viewer (with --save: only record)")
    parser.add_argument("--viewer-port", type=int, default=DEFAULT_VIEWER_PORT, metavar="PORT",
                        help="the viewer's port on 127.0.0.1: a viewer already there is used, "
                        f"else one is started (default {DEFAULT_VIEWER_PORT})")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S seconds (default: on Ctrl-C)")
    parser.add_argument("--schema-timeout", type=float, default=10.0, metavar="S",
                        help="how long to wait for a vehicle's record schema (default 10)")
    parser.add_argument("--quiet", action="store_true", help="say nothing but errors")
    add_zenoh_arguments(parser)


def _options(args: argparse.Namespace) -> ClientOptions:
    sysids = args.sysid or [1]
    options = options_from_args(args, sysids[0])
    if not args.zenoh_connect and not args.zenoh_listen and len(sysids) > 1:
        connect = tuple(c for n in sysids for c in ClientOptions.for_sysid(n).connect)
        options = ClientOptions(mode=options.mode, connect=connect)
    return options


def _check(args: argparse.Namespace) -> str | None:
    highest = wire.sysid_of_instance(wire.MAX_INSTANCE)
    if any(not 1 <= n <= highest for n in args.sysid or ()):
        return f"--sysid must be 1..{highest}"
    if args.duration is not None and not 0 < args.duration < math.inf:
        return "--duration must be a number of seconds > 0"
    if not 0 < args.schema_timeout < math.inf:
        return "--schema-timeout must be a number of seconds > 0"
    if args.no_spawn_viewer and not args.save:
        return "--no-spawn-viewer needs --save FILE.rrd (else nothing would see the view)"
    if args.save and Path(args.save).suffix != ".rrd":
        return "--save names an .rrd file"
    if not 1 <= args.viewer_port <= 65535:
        return "--viewer-port must be 1..65535"
    return None


def run(args: argparse.Namespace) -> int:
    problem = _check(args)
    if problem:
        print(f"morphquad view: {problem}", file=sys.stderr)
        return 2
    try:
        options = _options(args)
    except BusError as exc:
        print(f"morphquad view: {exc}", file=sys.stderr)
        return 2
    try:
        from gcs_scripts.analysis import rerun_log
    except ImportError as exc:
        print(f"morphquad view: needs the Rerun SDK ({exc}): pip install 'morphquad[view]'",
              file=sys.stderr)
        return 1
    rerun_log.switch_analytics_off()
    import rerun as rr

    out = None if args.quiet else sys.stderr
    rec = rerun_log.new_recording()
    sinks: list = []
    try:
        if not args.no_spawn_viewer:
            spawn_viewer(args.viewer_port)
            sinks.append(rr.GrpcSink(viewer_url(args.viewer_port)))
        if args.save:
            sinks.append(rr.FileSink(args.save))
    except ViewError as exc:
        print(f"morphquad view: {exc}", file=sys.stderr)
        return 1
    rec.set_sinks(*sinks, default_blueprint=rerun_log.blueprint())
    rerun_log.log_world(rec)
    view = LiveView(rec, options, args.sysid, schema_timeout_s=args.schema_timeout, out=out)
    reason = ["duration" if args.duration else "stopped"]

    def on_signal(signum: int) -> None:
        reason[0] = signal.Signals(signum).name
        view.request_stop()

    with stop_signals(on_signal):
        try:
            view.start()
            if out is not None:
                where = ", ".join(options.connect or options.listen)
                print(f"view: listening on the bus ({where}); the 3-D scene at "
                      f"{rerun_log.SCENE_HZ} Hz, the series at {rerun_log.SERIES_HZ} Hz",
                      file=out)
            view.run(args.duration)
        except ViewError as exc:
            print(f"morphquad view: {exc}", file=sys.stderr)
            return 1
        finally:
            view.close()
            rec.flush()
            rec.disconnect()
    if out is not None:
        counts = ", ".join(f"{t} {n}" for t, n in view.samples.items()) or "no samples"
        print(f"view: {reason[0]}: {counts}" + (f"; saved {args.save}" if args.save else ""),
              file=out)
    return 0
