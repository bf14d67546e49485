"""The Zenoh state bus, vehicle side: one session, one publisher per topic, the record schema.

The SITL publishes every sample that ``SampleBuilder`` makes on ``morphquad/<sysid>/<topic>``
(``autopilot.wire``), and serves the record schema on ``morphquad/<sysid>/schema`` both as a
queryable (a tool that starts later asks for it) and as one put at start (a tool already
listening gets it at once).

Rules that shape this module:

- The loop never blocks on Zenoh: every publisher uses congestion control DROP. A put failure
  (e.g. a transport going down) is counted, never raised into the loop.
- A payload holds one or more whole records of its topic, back to back. At real time each tick
  is its own payload; when the loop runs faster than the wall clock (``--speed N``, ``max``, or
  catching up after a stall), the records of the ticks that fall within ``coalesce_s`` of wall
  time go out as one payload. That bounds the message rate a subscriber sees to about
  1/coalesce_s per topic whatever the speed, which is what lets a Python capture keep every
  sample of a fast-forward run (measured: a Python subscriber loses samples above ~40k
  messages/s on these machines, but keeps up with the bytes).
- Default session: loopback only, peer mode, listening on tcp/127.0.0.1:7447+N (N = instance),
  multicast and gossip scouting off, so nothing leaves the machine unless asked.
- The session is closed on every exit path: use ``with StateBus(...)`` or call ``close()`` in
  a ``finally``; an open session with callbacks hangs the interpreter at exit.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Protocol

import numpy as np
import zenoh

from autopilot import wire
from autopilot.wire import ZENOH_PORT_BASE, instance_of_sysid
from sitl.loop import TICK_US

if TYPE_CHECKING:
    from autopilot.events import Event
    from sitl.samples import SampleBuilder

ZENOH_MODES = ("peer", "router", "client")
#: Transmission queue of the data priority, in batches of up to 64 KiB. Zenoh's default (2)
#: overflows under DROP during a subscriber stall of a few tens of milliseconds; 16 batches
#: hold about a second of all topics at 1 kHz.
TX_QUEUE_BATCHES = 16


class BusError(Exception):
    """The bus cannot start (bad option, port in use, ...); the message says what to change."""


def zenoh_error_text(exc: BaseException) -> str:
    """A ZError's message without the Rust source location that Zenoh appends."""
    text = str(exc)
    cut = text.find(" at /")
    return text[:cut] if cut > 0 else text


def default_endpoint(instance: int) -> str:
    """The endpoint the vehicle of ``instance`` listens on by default."""
    return f"tcp/127.0.0.1:{ZENOH_PORT_BASE + instance}"


def session_config(
    mode: str = "peer",
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
    *,
    tx_queue_batches: int | None = None,
) -> zenoh.Config:
    """A Zenoh session config with scouting off (no UDP multicast, no gossip): the session talks
    to exactly the endpoints given, nothing else. Shared by the vehicle and the ground tools."""
    if mode not in ZENOH_MODES:
        raise BusError(f"Zenoh mode {mode!r} unknown (choose from {', '.join(ZENOH_MODES)})")
    doc: dict = {
        "mode": mode,
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    if tx_queue_batches:
        doc["transport"] = {"link": {"tx": {"queue": {"size": {"data": tx_queue_batches}}}}}
    try:
        return zenoh.Config.from_json5(json.dumps(doc))
    except zenoh.ZError as exc:
        raise BusError(f"bad Zenoh configuration: {zenoh_error_text(exc)}") from None


@dataclass(frozen=True)
class BusOptions:
    """Where the vehicle's session listens and connects."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()

    def config(self) -> zenoh.Config:
        return session_config(
            self.mode, self.listen, self.connect, tx_queue_batches=TX_QUEUE_BATCHES
        )


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """The vehicle's Zenoh options: ``--zenoh-mode``, ``--zenoh-listen``, ``--zenoh-connect``,
    ``--no-zenoh``."""
    g = parser.add_argument_group("Zenoh state bus")
    g.add_argument(
        "--zenoh-mode",
        choices=ZENOH_MODES,
        default="peer",
        help="session mode (default peer; router: act as the router other tools join as "
        "clients; client: join a router given by --zenoh-connect)",
    )
    g.add_argument(
        "--zenoh-listen",
        action="append",
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default tcp/127.0.0.1:{ZENOH_PORT_BASE}+N "
        f"for instance N; e.g. tcp/0.0.0.0:{ZENOH_PORT_BASE} to accept other machines)",
    )
    g.add_argument(
        "--zenoh-connect",
        action="append",
        metavar="ENDPOINT",
        help="endpoint of a router or peer to join, repeatable (e.g. "
        f"tcp/192.168.1.10:{ZENOH_PORT_BASE})",
    )
    g.add_argument("--no-zenoh", action="store_true", help="no Zenoh session at all (no state bus)")


def bus_options_from_args(args: argparse.Namespace, instance: int) -> BusOptions | None:
    """The options parsed by ``add_bus_arguments``; None for ``--no-zenoh``."""
    if getattr(args, "no_zenoh", False):
        return None
    mode = getattr(args, "zenoh_mode", "peer") or "peer"
    connect = tuple(getattr(args, "zenoh_connect", None) or ())
    listen = tuple(getattr(args, "zenoh_listen", None) or ())
    if mode == "client":
        if not connect:
            raise BusError("--zenoh-mode client needs --zenoh-connect ENDPOINT (the router)")
        if listen:
            raise BusError("--zenoh-listen does not apply to --zenoh-mode client")
    elif not listen:
        listen = (default_endpoint(instance),)
    return BusOptions(mode=mode, listen=listen, connect=connect)


def bus_from_args(args: argparse.Namespace, sysid: int, instance: int) -> StateBus | None:
    """The vehicle's bus from the command line (not yet open: use it as a context manager);
    None for ``--no-zenoh``. Raises ``BusError`` for inconsistent options."""
    options = bus_options_from_args(args, instance)
    return None if options is None else StateBus(options, sysid)


class SampleSource(Protocol):
    """What the bus publishes after each tick: for the tick that ended at ``t_us``, the payload
    of each topic that is due (one or more whole records of that topic)."""

    def records(self, t_us: int) -> Mapping[str, bytes]: ...

    # Optional: ``skip(t_us)``, called instead of ``records`` while nobody subscribes.


#: Ticks between two checks whether anyone subscribes to the vehicle's topics.
MATCH_CHECK_TICKS = 50

#: (lag_us, overruns, step_us, speed) of the pacer and the MAVLink frames dropped by the flood
#: budgets so far, for the ``timing`` record.
TimingProbe = Callable[[], tuple[int, int, float, float, int]]


class VehicleSamples:
    """The SITL's samples, from ``sitl.samples.SampleBuilder``: state, reference, control and
    estimate every tick (as the offline recorder), the autopilot's events as they come, and
    the pacer's timing every ``timing_every`` ticks if a ``timing`` probe is given.

    ``events`` drains the events to publish; by default the autopilot's own queue
    (``autopilot.drain_events``). A process that also needs the events elsewhere (STATUSTEXT)
    drains them itself and passes a callable that hands them over.
    """

    def __init__(
        self,
        builder: SampleBuilder,
        *,
        events: Callable[[], list[Event]] | None = None,
        timing: TimingProbe | None = None,
        timing_every: int = 10,
    ) -> None:
        self.builder = builder
        self._events = events if events is not None else builder.autopilot.drain_events
        self._timing = timing
        self._timing_every = max(1, timing_every)
        self._ticks = 0

    def initial(self, t_us: int) -> dict[str, bytes]:
        """The state before the first tick (the offline run records it too, so that the
        reference and control of the first tick have their state)."""
        return {"state": self.builder.state(t_us)}

    def skip(self, t_us: int) -> None:
        """A tick nobody listens to: nothing is built, the events it had are dropped (not
        queued forever), and every sequence number still counts it, so that a subscriber
        that comes later sees the hole as a gap."""
        b = self.builder
        b.skip()
        if b.autopilot.ekf is not None:
            b.skip(("ekf",))
        events = self._events()
        if events:
            b.skip(("event",), len(events))
        self._ticks += 1
        if self._timing is not None and self._ticks % self._timing_every == 0:
            b.skip(("timing",))

    def stretch(self, t_us: int, ticks: int,
                rows: Mapping[str, np.ndarray] | None) -> dict[str, bytes]:
        """``records`` (or ``skip``) of ``ticks`` ticks up to ``t_us`` that a compiled driver
        ran (``sitl.batched``): ``rows``, the records it built of the four 1 kHz topics,
        numbered by the builder (None: nobody listened, they were only counted), then the
        events and the timing records of those ticks."""
        b = self.builder
        events = self._events()
        first, self._ticks = self._ticks, self._ticks + ticks
        every = self._timing_every
        timings = self._ticks // every - first // every if self._timing is not None else 0
        if rows is None:
            if events:
                b.skip(("event",), len(events))
            if timings:
                b.skip(("timing",), timings)
            return {}
        out = {topic: r.tobytes() for topic, r in rows.items()}
        if events:
            out["event"] = b"".join(
                b.event(ev.t_us, ev.kind, ev.value, ev.text) for ev in events
            )
        if timings:
            probe = self._timing()
            last = self._ticks // every * every  # the last tick of a timing record
            out["timing"] = b"".join(
                b.timing(t_us - (self._ticks - k) * TICK_US, *probe)
                for k in range(last - (timings - 1) * every, last + 1, every)
            )
        return out

    def records(self, t_us: int) -> dict[str, bytes]:
        b = self.builder
        out = {
            "state": b.state(t_us),
            "reference": b.reference(),
            "control": b.control(),
            "estimate": b.estimate(),
        }
        if b.autopilot.ekf is not None:
            out["ekf"] = b.ekf()
        events = self._events()
        if events:
            out["event"] = b"".join(
                b.event(ev.t_us, ev.kind, ev.value, ev.text) for ev in events
            )
        self._ticks += 1
        if self._timing is not None and self._ticks % self._timing_every == 0:
            out["timing"] = b.timing(t_us, *self._timing())
        return out


@dataclass
class BusStats:
    """Counters of a bus; ``put_failures`` is the one that should stay 0."""

    records: dict[str, int] = field(default_factory=lambda: dict.fromkeys(wire.TOPICS, 0))
    puts: int = 0  #: Zenoh messages sent (each holding one or more records)
    put_failures: int = 0  #: puts that raised (the records are lost)
    flush_ns_total: int = 0  #: wall time spent in put() calls [ns]
    flush_ns_max: int = 0
    last_error: str = ""


class StateBus:
    """The vehicle's Zenoh session and its publishers; an Attachment of ``sitl.loop.SimLoop``.

    ::

        with StateBus(options, sysid) as bus:  # or bus_from_args(args, sysid, instance)
            bus.attach(VehicleSamples(SampleBuilder(plant, autopilot)), t_us=loop.t_us)
            loop.attachments.append(bus)
            ...  # run the loop
    """

    def __init__(
        self,
        options: BusOptions | None = None,
        sysid: int = 1,
        source: SampleSource | None = None,
        *,
        coalesce_s: float = 0.0005,
        max_batch: int = 200,
    ) -> None:
        self.options = options or BusOptions(listen=(default_endpoint(instance_of_sysid(sysid)),))
        self.sysid = sysid
        self.source = source
        self.stats = BusStats()
        self._coalesce_ns = int(coalesce_s * 1e9)
        self._max_batch = max_batch
        self._session: zenoh.Session | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        #: whether each topic has a subscriber, kept by Zenoh's matching listeners: asking
        #: every publisher (~3 us each) cost more than the rest of the bus at --speed max
        self._matched: dict[str, bool] = {}
        self._matching_listeners: list[zenoh.MatchingListener] = []
        self._queryable: zenoh.Queryable | None = None
        self._pending: dict[str, list[bytes]] = {t: [] for t in wire.TOPICS}
        self._pending_ticks = 0
        self._last_flush_ns = 0
        self._record_size = {t: dt.itemsize for t, dt in wire.RECORDS.items()}
        self._ticks = 0
        self._listened = True  # until the first check: never miss the start of a capture
        self._schema = wire.schema_json()
        self._schema_key = wire.zenoh_key(sysid, wire.SCHEMA_TOPIC)

    # --- lifetime ------------------------------------------------------------------------------

    @property
    def is_open(self) -> bool:
        return self._session is not None

    @property
    def subscribed(self) -> bool:
        """Whether a subscriber of the state topic (a capture) is connected, as the bus itself
        knows it (Zenoh's matching listener): once true, the next check of the loop (within
        MATCH_CHECK_TICKS ticks) publishes. Asking the publisher's matching status instead could
        say yes before the listener has told the bus, and a fast loop would then run its next
        ticks unpublished."""
        return self._matched.get("state", False)

    def wait_for_subscriber(self, timeout_s: float, settle_s: float = 0.2) -> bool:
        """Wait (before the loop starts) until a subscriber of the state topic is there, then
        ``settle_s`` more so that its routes are complete; False after ``timeout_s``. At
        ``--speed max`` a capture that joins late misses the first seconds of a flight, so
        a launcher that starts both (``morphquad fly --spawn``) waits for it here."""
        deadline = time.monotonic() + timeout_s
        while not self.subscribed:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        time.sleep(settle_s)
        return True

    def open(self) -> StateBus:
        """Open the session, declare the publishers and the schema queryable, put the schema."""
        if self._session is not None:
            return self
        zenoh.init_log_from_env_or("error")
        try:
            session = zenoh.open(self.options.config())
        except zenoh.ZError as exc:
            where = ", ".join(self.options.listen or self.options.connect)
            raise BusError(
                f"cannot open the Zenoh session ({self.options.mode}, {where}): "
                f"{zenoh_error_text(exc)}; choose another --zenoh-listen or use --no-zenoh"
            ) from None
        self._session = session
        try:
            for topic in wire.TOPICS:
                pub = self._publishers[topic] = session.declare_publisher(
                    wire.zenoh_key(self.sysid, topic),
                    congestion_control=zenoh.CongestionControl.DROP,
                )
                self._matching_listeners.append(
                    pub.declare_matching_listener(partial(self._on_matching, topic)))
                self._on_matching(topic)
            # A callback, not a channel: the schema is constant, so answering from Zenoh's
            # thread needs nothing from the loop, and a tool gets it even while the loop stalls.
            self._queryable = session.declare_queryable(self._schema_key, self._answer_schema)
            session.put(self._schema_key, self._schema, encoding=zenoh.Encoding.APPLICATION_JSON)
        except BaseException:
            self.close()
            raise
        self._last_flush_ns = time.perf_counter_ns()
        if self._pending_ticks:  # an initial state attached before the session was open
            self._flush_with(self._publishers)
        return self

    def close(self) -> None:
        """Send what is pending and close the session (idempotent, safe on every exit path)."""
        session, self._session = self._session, None
        if session is None:
            return
        try:
            self._flush_with(self._publishers)
        finally:
            self._publishers = {}
            self._matching_listeners = []
            self._matched = {}
            self._queryable = None
            session.close()

    def __enter__(self) -> StateBus:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _on_matching(self, topic: str, _status: object = None) -> None:
        """A topic's subscribers came or went (Zenoh's thread; also once at start): the
        status is read again here, so that the last change always leaves the right one."""
        pub = self._publishers.get(topic)
        self._matched[topic] = pub is not None and pub.matching_status.matching

    def _answer_schema(self, query: zenoh.Query) -> None:
        query.reply(self._schema_key, self._schema, encoding=zenoh.Encoding.APPLICATION_JSON)

    # --- the loop's side -----------------------------------------------------------------------

    def attach(self, source: SampleSource, t_us: int | None = None) -> None:
        """Publish ``source``'s records after every tick. With ``t_us`` (the loop's time before
        its first tick) and a source that has ``initial(t_us)``, that first state goes out too
        (queued until the session is open)."""
        self.source = source
        initial = getattr(source, "initial", None)
        if t_us is not None and initial is not None:
            for topic, payload in initial(t_us).items():
                self._pending[topic].append(payload)
            self._pending_ticks += 1
            if self._session is not None:
                self._flush_with(self._publishers)

    def poll(self, t_us: int) -> None:
        """Attachment hook; the bus takes no input from the loop's start of tick."""

    def after_tick(self, t_us: int) -> None:
        """Publish the samples the source has for the tick that ended at ``t_us``. While no
        subscriber is connected (checked every MATCH_CHECK_TICKS ticks) nothing is built nor
        sent: building the records is most of the bus's cost, and at --speed max it would
        halve the real-time factor for nobody. Sequence numbers count ticks all the same
        (``skip``), so a subscriber that was not matched yet sees the samples it missed as a
        gap, never as a silent hole in time."""
        if self.source is None or self._session is None:
            return
        self._count_ticks(1)
        if self._listened:
            self.publish(self.source.records(t_us))
        else:
            skip = getattr(self.source, "skip", None)
            if skip is not None:
                skip(t_us)

    @property
    def wants_records(self) -> bool:
        """Whether the records of the next ticks go out (someone subscribed at the last
        check): a compiled driver builds them only then."""
        return self.source is not None and self._session is not None and self._listened

    def after_ticks(self, t_us: int, ticks: int,
                    rows: Mapping[str, np.ndarray] | None) -> None:
        """``after_tick`` of ``ticks`` ticks up to ``t_us`` that a compiled driver ran, with
        the records it built of them (``VehicleSamples.stretch``; None while
        ``wants_records`` was false)."""
        if self.source is None or self._session is None:
            return
        records = self.source.stretch(t_us, ticks, rows)  # type: ignore[attr-defined]
        if rows is not None:
            self.publish(records)
        self._count_ticks(ticks)

    def _count_ticks(self, ticks: int) -> None:
        """Ticks since the last check whether anyone subscribes; checked every
        MATCH_CHECK_TICKS."""
        self._ticks += ticks
        if self._ticks >= MATCH_CHECK_TICKS:
            self._ticks = 0
            listened = any(self._matched.values())
            if self._listened and not listened:
                # what is still pending goes now (to nobody), not as stale records at the
                # head of the next subscriber's stream
                self._flush_with(self._publishers)
            self._listened = listened

    def publish(self, records: Mapping[str, bytes]) -> None:
        """Queue one tick's payloads (topic -> whole records) and send them, together with any
        earlier ones still pending, once ``coalesce_s`` of wall time has passed since the last
        send. Never blocks (DROP), never raises for a failed put (counted)."""
        if self._session is None:
            return
        pending = self._pending
        for topic, payload in records.items():
            pending[topic].append(payload)
        self._pending_ticks += 1
        now = time.perf_counter_ns()
        if now - self._last_flush_ns >= self._coalesce_ns or self._pending_ticks >= self._max_batch:
            self._flush_with(self._publishers)

    def flush(self) -> None:
        """Send everything pending now."""
        if self._session is not None:
            self._flush_with(self._publishers)

    def _flush_with(self, publishers: dict[str, zenoh.Publisher]) -> None:
        stats = self.stats
        t0 = time.perf_counter_ns()
        for topic, parts in self._pending.items():
            if not parts:
                continue
            payload = parts[0] if len(parts) == 1 else b"".join(parts)
            parts.clear()
            try:
                publishers[topic].put(payload)
            except zenoh.ZError as exc:
                stats.put_failures += 1
                stats.last_error = zenoh_error_text(exc)
                continue
            stats.puts += 1
            stats.records[topic] += len(payload) // self._record_size[topic]
        t1 = time.perf_counter_ns()
        self._pending_ticks = 0
        self._last_flush_ns = t1
        stats.flush_ns_total += t1 - t0
        if t1 - t0 > stats.flush_ns_max:
            stats.flush_ns_max = t1 - t0
