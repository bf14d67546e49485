"""``morphquad capture``: record a vehicle's Zenoh streams and its MAVLink link into a run
directory (docs/run-directory.md) that ``morphquad report`` reads.

- Zenoh: subscribes to ``morphquad/<sysid>/**``, fetches the record schema (query, retried
  until the vehicle answers or ``--schema-timeout``), writes every payload as it came to
  ``streams/<topic>.bin`` through ``RunWriter`` in batches, and checks each topic's sequence
  numbers: lost samples are counted, listed in ``manifest.json`` and printed.
- MAVLink (``--mavlink ADDRESS``, a pymavlink connection string): every packet received and
  sent on it goes to ``telemetry.tlog``.
- At the end it writes ``flight.ulg``, the run as a PX4 log (``gcs_scripts.analysis.flight_log``;
  ``--no-ulog`` skips it).
- Stops on ``--duration``, SIGINT or SIGTERM; everything received until then is kept, and a
  capture killed outright keeps all but its last half second (the writers flush regularly).

``Capture`` is the same thing as a Python API for mission scripts::

    with Capture("runs/square", sysid=1, mavlink_connection=conn, manifest={...}) as cap:
        ...  # fly
    print(cap.manifest["lost_samples"])
"""

from __future__ import annotations

import argparse
import array
import collections
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import zenoh

from autopilot import wire
from gcs_scripts.analysis.flight_log import ULOG_NAME, write_flight_log
from gcs_scripts.link.tlog import MavlinkRecorder, TlogTap, TlogWriter
from gcs_scripts.link.zenoh_config import (
    ClientOptions,
    add_zenoh_arguments,
    open_session,
    options_from_args,
)
from gcs_scripts.runs.rundir import MANIFEST_NAME, RunDirError, RunWriter, check_schema
from gcs_scripts.runs.stream_tally import SequenceTally
from gcs_scripts.signals import stop_signals
from sitl.bus import BusError

TLOG_NAME = "telemetry.tlog"
#: What a capture does when its vehicle falls silent.
ON_SILENCE = ("stop", "warn")
#: The command's default silence [s]: a running vehicle sends a sample every millisecond.
SILENCE_S = 5.0
#: How often the writer thread takes what arrived and appends it to the streams.
DRAIN_INTERVAL_S = 0.1


class CaptureError(Exception):
    """The capture cannot start or run; the message says what to check."""


def _version() -> str:
    try:
        return metadata.version("morphquad")
    except metadata.PackageNotFoundError:
        return "unknown"


def fetch_schema(
    session: zenoh.Session,
    sysid: int,
    timeout_s: float = 10.0,
    stop: threading.Event | None = None,
    put_box: list | None = None,
) -> dict:
    """The record schema of vehicle ``sysid``: asked for on ``morphquad/<sysid>/schema`` again
    and again until it answers (or a schema put arrives in ``put_box``) or ``timeout_s``."""
    key = wire.zenoh_key(sysid, wire.SCHEMA_TOPIC)

    def decode(payload: bytes) -> dict:
        try:
            return json.loads(payload)
        except ValueError as exc:
            raise CaptureError(f"the schema on {key} is not JSON: {exc}") from None

    deadline = time.monotonic() + timeout_s
    while True:
        if put_box:
            return decode(put_box[0])
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise CaptureError(
                f"no record schema on {key} within {timeout_s:g} s: is the vehicle running with "
                "its Zenoh bus (not --no-zenoh), and does --zenoh-connect name its endpoint?"
            )
        if stop is not None and stop.is_set():
            raise CaptureError("interrupted while waiting for the vehicle's schema")
        t_try = time.monotonic()
        for reply in session.get(key, timeout=min(1.0, max(remaining, 0.05))):
            if reply.ok is not None:
                return decode(reply.ok.payload.to_bytes())
        # No queryable reachable yet: get() returns at once, so do not spin.
        time.sleep(max(0.0, 0.1 - (time.monotonic() - t_try)))


class Capture:
    """Records the Zenoh streams (and optionally a MAVLink link) of one vehicle.

    ``mavlink`` is a connection string that the capture opens and reads itself;
    ``mavlink_connection`` an existing pymavlink connection that its owner keeps reading (a
    mission script), whose packets in and out are tapped into the tlog.
    ``manifest`` adds to the run's manifest (scenario, controller, parameters, speed...).
    """

    def __init__(
        self,
        out: str | Path,
        *,
        sysid: int = 1,
        zenoh_options: ClientOptions | None = None,
        mavlink: str | None = None,
        mavlink_connection: Any = None,
        mavlink_heartbeat: bool = False,
        schema_timeout_s: float = 10.0,
        manifest: Mapping[str, Any] | None = None,
        progress: TextIO | None = None,
        progress_interval_s: float = 1.0,
        track_arrivals: Iterable[str] = (),
        ulog: bool = True,
        silence_s: float | None = None,
        on_silence: str = "stop",
    ) -> None:
        if mavlink and mavlink_connection is not None:
            raise ValueError("give either mavlink (an address) or mavlink_connection, not both")
        self.out = Path(out)
        self.sysid = sysid
        self.zenoh_options = zenoh_options or ClientOptions.for_sysid(sysid)
        self.mavlink = mavlink
        self.mavlink_connection = mavlink_connection
        self.mavlink_heartbeat = mavlink_heartbeat
        self.schema_timeout_s = schema_timeout_s
        self.extra_manifest = dict(manifest or {})
        self.progress = progress
        self.progress_interval_s = progress_interval_s
        self._progress_tty = bool(progress is not None and progress.isatty())
        self._progress_count = 0
        self._progress_dirty = False
        self.track_arrivals = frozenset(track_arrivals)
        self.ulog = ulog
        if on_silence not in ON_SILENCE:
            raise ValueError(f"on_silence must be one of {', '.join(ON_SILENCE)}")
        #: No sample and no MAVLink packet for this long [wall s] is a silent vehicle (None:
        #: never): ``on_silence`` "stop" ends the capture (``silent`` is then True), "warn"
        #: prints a warning and keeps recording. Each silence is listed in the manifest.
        self.silence_s = silence_s
        self.on_silence = on_silence
        self.silent = False
        self.silences: list[dict[str, float]] = []
        self._heard = 0.0  #: wall time [monotonic] of the last sample or MAVLink packet
        self._heard_mav = -1
        self._in_silence = False
        #: The final manifest, once stopped.
        self.manifest: dict[str, Any] | None = None
        #: For the topics in ``track_arrivals``: per payload, the sequence number of its last
        #: record and its arrival time (``time.monotonic_ns()`` in Zenoh's callback), for
        #: latency measurements (``gcs_scripts.bench.state_bus``).
        self.arrivals: dict[str, tuple[array.array, array.array]] = {
            t: (array.array("q"), array.array("q")) for t in self.track_arrivals
        }
        self.tallies: dict[str, SequenceTally] = {}
        self.unknown: collections.Counter[str] = collections.Counter()
        self.malformed: collections.Counter[str] = collections.Counter()

        self._prefix = wire.zenoh_key(sysid, "")
        self._schema_key = wire.zenoh_key(sysid, wire.SCHEMA_TOPIC)
        self._inbox: collections.deque = collections.deque()
        self._schema_box: list[bytes] = []
        self._stop = threading.Event()
        self._session_closed = threading.Event()
        self._session: zenoh.Session | None = None
        self._subscriber: zenoh.Subscriber | None = None  # kept: a dropped one may undeclare
        self._writer: RunWriter | None = None
        self._dtypes: dict[str, np.dtype] = {}
        self._schema: dict = {}
        self._thread: threading.Thread | None = None
        self._recorder: MavlinkRecorder | None = None
        self._tap: TlogTap | None = None
        self._tlog: TlogWriter | None = None
        self._started_wall = ""
        self._t0 = 0.0
        self._stopped = False
        self._writer_error: BaseException | None = None

    # --- the Zenoh side (callbacks run on Zenoh's threads: keep them tiny) ----------------------

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if key == self._schema_key:
            self._schema_box.append(sample.payload.to_bytes())
            return
        self._inbox.append((key, sample.payload.to_bytes()))

    def _on_sample_timed(self, sample: zenoh.Sample) -> None:
        now = time.monotonic_ns()
        key = str(sample.key_expr)
        if key == self._schema_key:
            self._schema_box.append(sample.payload.to_bytes())
            return
        self._inbox.append((key, sample.payload.to_bytes(), now))

    # --- lifetime -------------------------------------------------------------------------------

    def start(self) -> Capture:
        """Join the bus, get the schema, create the run directory, start recording.
        Raises ``CaptureError`` (and leaves nothing open) if the vehicle does not answer."""
        try:
            self._start()
        except BaseException:
            self._shutdown()
            raise
        return self

    def _start(self) -> None:
        if (self.out / MANIFEST_NAME).exists():  # fail before waiting for any vehicle
            raise CaptureError(f"{self.out}: already holds a run; choose a new directory")
        try:
            self._session = open_session(self.zenoh_options, timeout_s=self.schema_timeout_s)
        except BusError as exc:
            raise CaptureError(str(exc)) from None
        callback = self._on_sample_timed if self.track_arrivals else self._on_sample
        # Subscribe before asking for the schema, so nothing published meanwhile is missed.
        self._subscriber = self._session.declare_subscriber(f"{self._prefix}**", callback)
        schema = fetch_schema(
            self._session, self.sysid, self.schema_timeout_s, self._stop, self._schema_box
        )
        try:
            self._dtypes = check_schema(schema, f"the schema of vehicle {self.sysid}")
        except RunDirError as exc:
            raise CaptureError(f"{exc}; capture with the morphquad release the vehicle runs"
                               ) from None
        self._schema = schema
        self.tallies = {t: SequenceTally() for t in self._dtypes}
        self._started_wall = datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
        self._t0 = time.monotonic()
        try:
            self._writer = RunWriter(self.out, manifest=self._manifest("running"),
                                     schema=self._schema)
        except (RunDirError, OSError) as exc:
            raise CaptureError(f"cannot create the run directory: {exc}") from None
        if self.mavlink:
            try:
                self._recorder = MavlinkRecorder(
                    self.mavlink, self.out / TLOG_NAME, heartbeat=self.mavlink_heartbeat
                ).start()
            except OSError as exc:
                # nothing was recorded: leave no half-made run directory blocking --out
                self._writer.discard()
                self._writer = None
                raise CaptureError(str(exc)) from None
        elif self.mavlink_connection is not None:
            self._tlog = TlogWriter(self.out / TLOG_NAME)
            self._tap = TlogTap(self.mavlink_connection, self._tlog)
        # A daemon: a caller that never calls stop() must not be kept alive by this thread too.
        self._thread = threading.Thread(target=self._write_loop, name="capture-writer", daemon=True)
        self._thread.start()

    def request_stop(self) -> None:
        """Ask the capture to end (safe from a signal handler); ``stop()`` finishes it."""
        self._stop.set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait until a stop is requested or ``timeout_s`` passes; True if stop was requested."""
        return self._stop.wait(timeout_s)

    def stop(self, reason: str = "stopped") -> dict[str, Any]:
        """End the capture: leave the bus, write what arrived, the manifest; returns it."""
        if self._stopped:
            return self.manifest or {}
        self._stop.set()
        self._shutdown()
        self._stopped = True
        if self._writer is None:
            return {}
        self.manifest = self._manifest(reason)
        self._writer.close(self.manifest)
        self.manifest = json.loads((self.out / MANIFEST_NAME).read_text())
        if self.ulog:
            self._write_ulog()
        self._print_summary()
        if self._writer_error is not None:
            raise CaptureError(f"writing {self.out} failed: {self._writer_error}")
        return self.manifest

    def _shutdown(self) -> None:
        """Close the session first (no more samples), then drain what came, then MAVLink."""
        self._stop.set()
        session, self._session = self._session, None
        if session is not None:
            session.close()  # returns once no callback runs any more
        self._subscriber = None
        self._session_closed.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._recorder is not None:
            self._recorder.stop()
        if self._tap is not None:
            self._tap.detach()
        if self._tlog is not None:
            self._tlog.close()
        if self._writer is not None and not self._writer.closed and self._writer_error:
            self._writer.abort()

    def __enter__(self) -> Capture:
        return self.start()

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.stop("stopped" if exc_type is None else "error")

    # --- the writer thread ----------------------------------------------------------------------

    def _write_loop(self) -> None:
        next_progress = time.monotonic() + self.progress_interval_s
        self._heard = time.monotonic()
        try:
            while not self._stop.wait(DRAIN_INTERVAL_S):
                self._drain()
                self._check_silence()
                if self.progress is not None and time.monotonic() >= next_progress:
                    next_progress += self.progress_interval_s
                    self._print_progress()
            # Samples may land until the session is closed: wait for that, then take the rest.
            self._session_closed.wait()
            self._drain()
        except BaseException as exc:  # keep the thread's failure for stop() to report
            self._writer_error = exc

    def _check_silence(self) -> None:
        """Note what arrived; a silence of ``silence_s`` stops or warns, once per silence
        (each listed with when it began and how long it lasted, in wall seconds)."""
        now = time.monotonic()
        mav = self._mavlink_counts()
        received = mav["received"] if mav else 0
        if received != self._heard_mav:
            self._heard_mav, self._heard = received, now
        quiet = now - self._heard
        ongoing = self.silences[-1] if self.silences and self._in_silence else None
        if self.silence_s is None or quiet < self.silence_s:
            self._in_silence = False
            return
        if ongoing is not None:
            ongoing["for_s"] = round(quiet, 3)
            return
        self._in_silence = True
        self.silences.append({"at_s": round(self._heard - self._t0, 3), "for_s": round(quiet, 3)})
        what = f"vehicle {self.sysid} silent for {self.silence_s:g} s (no sample, no MAVLink)"
        if self.progress is not None:
            ending = "stopping" if self.on_silence == "stop" else "still recording"
            self.progress.write(f"{chr(10) if self._progress_dirty else ''}capture: WARNING "
                                f"{what}; {ending}\n")
            self._progress_dirty = False
            self.progress.flush()
        if self.on_silence == "stop":
            self.silent = True
            self._stop.set()

    def _drain(self) -> None:
        inbox = self._inbox
        if inbox:
            self._heard = time.monotonic()
        batches: dict[str, list[bytes]] = collections.defaultdict(list)
        timed: dict[str, list[int]] = collections.defaultdict(list)
        prefix, n_prefix = self._prefix, len(self._prefix)
        while True:
            try:
                item = inbox.popleft()
            except IndexError:
                break
            key = item[0]
            topic = key[n_prefix:] if key.startswith(prefix) else key
            if topic not in self._dtypes:
                self.unknown[topic] += 1
                continue
            batches[topic].append(item[1])
            if len(item) > 2:
                timed[topic].append(item[2])
        for topic, payloads in batches.items():
            self._record(topic, payloads, timed.get(topic))

    def _record(self, topic: str, payloads: list[bytes], arrivals: list[int] | None) -> None:
        dt = self._dtypes[topic]
        size = dt.itemsize
        if any(len(p) % size or not p for p in payloads):
            keep = [i for i, p in enumerate(payloads) if p and len(p) % size == 0]
            self.malformed[topic] += len(payloads) - len(keep)
            if arrivals:
                arrivals = [arrivals[i] for i in keep]
            payloads = [payloads[i] for i in keep]
            if not payloads:
                return
        data = b"".join(payloads)
        records = np.frombuffer(data, dtype=dt)
        self.tallies[topic].feed(records["seq"], records["t_us"])
        assert self._writer is not None
        self._writer.write(topic, data)
        if arrivals and topic in self.arrivals:
            last = np.cumsum([len(p) // size for p in payloads]) - 1
            seqs, times = self.arrivals[topic]
            seqs.extend(records["seq"][last].astype(np.int64).tolist())
            times.extend(arrivals)

    def _write_ulog(self) -> None:
        """flight.ulg beside the streams; a failure is reported and keeps the capture."""
        try:
            write_flight_log(self.out)
        except (RunDirError, OSError, ValueError) as exc:
            print(f"capture: {ULOG_NAME} not written: {exc}", file=self.progress or sys.stderr)

    # --- reporting ------------------------------------------------------------------------------

    @property
    def lost_samples(self) -> dict[str, int]:
        return {t: tally.lost for t, tally in self.tallies.items()}

    @property
    def samples(self) -> dict[str, int]:
        return {t: tally.samples for t, tally in self.tallies.items()}

    def _mavlink_counts(self) -> dict[str, int] | None:
        if self._recorder is not None:
            return {"received": self._recorder.received, "sent": self._recorder.sent}
        if self._tap is not None:
            return {"received": self._tap.received, "sent": self._tap.sent}
        return None

    def _manifest(self, status: str) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "kind": "capture",
            "sysid": self.sysid,
            "version": _version(),
            "record_version": wire.RECORD_VERSION,
            "capture": {
                "status": status,
                "started": self._started_wall,
                "wall_s": round(time.monotonic() - self._t0, 3) if self._t0 else 0.0,
                "zenoh": self.zenoh_options.describe(),
                "mavlink": self.mavlink
                or ("(connection of the caller)" if self.mavlink_connection is not None else None),
                "mavlink_packets": self._mavlink_counts(),
                "streams": {t: tally.as_dict() for t, tally in self.tallies.items()},
                "unknown_topics": dict(self.unknown),
                "malformed_payloads": dict(self.malformed),
                "silences": self.silences,
            },
            "lost_samples": self.lost_samples,
            "lost_total": sum(self.lost_samples.values()),
        }
        for key, value in self.extra_manifest.items():
            doc.setdefault(key, value)
        return doc

    def _print_progress(self) -> None:
        assert self.progress is not None
        elapsed = time.monotonic() - self._t0
        state = self.tallies.get("state")
        n = state.samples if state else 0
        lost = sum(self.lost_samples.values())
        line = f"capture {elapsed:7.1f} s  state {n} ({n / max(elapsed, 1e-9):.0f}/s)  lost {lost}"
        quiet = time.monotonic() - self._heard
        if quiet >= 2 * DRAIN_INTERVAL_S + 1.0:
            line += f"  SILENT {quiet:.0f} s"
        mav = self._mavlink_counts()
        if mav is not None:
            line += f"  mavlink in {mav['received']} out {mav['sent']}"
        # On a terminal one line updated in place; in a log file one line per 10 updates.
        if self._progress_tty:
            self.progress.write("\r" + line)
            self._progress_dirty = True
        elif self._progress_count % 10 == 0:
            self.progress.write(line + "\n")
        self._progress_count += 1
        self.progress.flush()

    def _print_summary(self) -> None:
        if self.progress is None or self.manifest is None:
            return
        counts = ", ".join(f"{t} {n}" for t, n in self.samples.items() if n)
        lost = self.manifest["lost_total"]
        out = self.progress
        if self._progress_dirty:
            out.write("\n")
        out.write(f"capture: {self.out}: {counts or 'no samples'}\n")
        if lost:
            parts = ", ".join(f"{t} {n}" for t, n in self.lost_samples.items() if n)
            out.write(f"capture: LOST {lost} samples ({parts})\n")
        else:
            out.write("capture: no samples lost\n")
        mav = self._mavlink_counts()
        if mav is not None:
            out.write(f"capture: {TLOG_NAME}: {mav['received']} packets in, {mav['sent']} out\n")
        out.flush()


# --- the subcommand ---------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="run directory to create")
    parser.add_argument("--sysid", type=int, default=1, help="vehicle system id (default 1)")
    parser.add_argument(
        "--duration", type=float, metavar="S", help="stop after S seconds (default: on Ctrl-C)"
    )
    parser.add_argument(
        "--mavlink",
        metavar="ADDRESS",
        help="also record this MAVLink link into telemetry.tlog: a pymavlink connection "
        f"string, e.g. udpin:127.0.0.1:{wire.GCS_REMOTE_PORT} (the vehicle's GCS stream)",
    )
    parser.add_argument(
        "--mavlink-heartbeat",
        action="store_true",
        help="send a GCS heartbeat once a second on --mavlink (for udpout:/tcp: links, where "
        "the vehicle learns our address from what we send)",
    )
    parser.add_argument(
        "--schema-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="how long to wait for the vehicle to answer (default 10)",
    )
    parser.add_argument(
        "--silence",
        type=float,
        default=SILENCE_S,
        metavar="S",
        help="the vehicle is silent after S seconds with no sample and no MAVLink packet "
        f"(default {SILENCE_S:g}; 0: never)",
    )
    parser.add_argument(
        "--on-silence",
        choices=ON_SILENCE,
        default="stop",
        help="when it is silent: stop the capture (default; exit status 1) or warn and "
        "keep recording",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.add_argument("--no-ulog", action="store_true",
                        help=f"do not write {ULOG_NAME}, the PX4 log of the capture")
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    highest = wire.sysid_of_instance(wire.MAX_INSTANCE)
    if not 1 <= args.sysid <= highest:
        print(f"morphquad capture: --sysid must be 1..{highest}, got {args.sysid}",
              file=sys.stderr)
        return 2
    for name, value in (("--duration", args.duration), ("--schema-timeout", args.schema_timeout),
                        ("--silence", args.silence or None)):
        if value is not None and not 0 < value < math.inf:
            print(f"morphquad capture: {name} must be a number of seconds > 0, got {value}",
                  file=sys.stderr)
            return 2
    try:
        options = options_from_args(args, args.sysid)
    except BusError as exc:
        print(f"morphquad capture: {exc}", file=sys.stderr)
        return 2
    cap = Capture(
        args.out,
        sysid=args.sysid,
        zenoh_options=options,
        mavlink=args.mavlink,
        mavlink_heartbeat=args.mavlink_heartbeat,
        schema_timeout_s=args.schema_timeout,
        progress=None if args.quiet else sys.stderr,
        ulog=not args.no_ulog,
        silence_s=args.silence or None,
        on_silence=args.on_silence,
    )
    reason = ["duration" if args.duration else "stopped"]

    def on_signal(signum: int) -> None:
        reason[0] = signal.Signals(signum).name
        cap.request_stop()

    with stop_signals(on_signal):
        try:
            cap.start()
        except CaptureError as exc:
            print(f"morphquad capture: {exc}", file=sys.stderr)
            return 130 if reason[0] in ("SIGINT", "SIGTERM") else 1
        except OSError as exc:  # e.g. the run directory cannot be created
            print(f"morphquad capture: {exc}", file=sys.stderr)
            return 1
        if cap.progress is not None:
            print(f"capture: recording vehicle {args.sysid} into {args.out}", file=sys.stderr)
        try:
            cap.wait(args.duration)
        except BaseException:  # whatever happens while waiting, close the session, keep the run
            cap.stop("error")
            raise
        if cap.silent:
            reason[0] = "vehicle silent"
        try:
            cap.stop(reason[0])
        except CaptureError as exc:
            print(f"morphquad capture: {exc}", file=sys.stderr)
            return 1
        if cap.silent:
            print(f"morphquad capture: vehicle {args.sysid} fell silent (no sample, no MAVLink "
                  f"for {args.silence:g} s); stopped, the run is in {args.out}", file=sys.stderr)
            return 1
        return 0
