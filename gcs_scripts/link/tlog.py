"""Telemetry logs (.tlog): every MAVLink packet in and out of a link, as QGroundControl and
MAVProxy write them, so that pymavlink's ``mavlogdump.py`` / ``mavgraph.py``, MAVExplorer and
QGC replay read them as they are.

Format: per packet, the 8-byte big-endian UNIX time in microseconds of its reception (or
sending), then the raw packet bytes. The two low bits of the time are cleared: MAVProxy uses
them for a link number and pymavlink reads them as such (0 here: one link).

- ``TlogWriter``: the file, thread-safe, flushed to the kernel every ``flush_interval_s``.
- ``TlogTap``: records the packets an existing pymavlink connection receives and sends (its
  parser's callbacks); the connection's owner keeps reading it as before.
- ``MavlinkRecorder``: opens a connection string (``udpin:127.0.0.1:14550``, ``tcp:...``),
  reads it on its own thread and records everything; optionally heartbeats as a GCS.
"""

from __future__ import annotations

import os
import struct
import threading
import time
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from gcs_scripts.link import GCS_COMPONENT, GCS_SYSTEM
from gcs_scripts.link.mavconn import open_mavlink

_TIME = struct.Struct(">Q")
_LINK_BITS = ~3


def tlog_time_us(t_unix_s: float | None = None) -> int:
    """A tlog timestamp: UNIX time in microseconds, link bits cleared."""
    t = time.time() if t_unix_s is None else t_unix_s
    return int(t * 1e6) & _LINK_BITS


class TlogWriter:
    """Append-only tlog file; safe to use from several threads."""

    def __init__(self, path: str | os.PathLike, flush_interval_s: float = 0.5) -> None:
        self.path = Path(path)
        self._file = open(self.path, "ab")
        self._lock = threading.Lock()
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self.packets = 0
        self.bytes = 0

    def write_packet(self, packet: bytes, t_unix_s: float | None = None) -> None:
        """Record one raw MAVLink packet with its time (now if not given)."""
        self.write(_TIME.pack(tlog_time_us(t_unix_s)) + bytes(packet))

    def write(self, entry: bytes) -> None:
        """Record one already timestamped entry (8-byte time + packet)."""
        with self._lock:
            if self._file.closed:
                return
            self._file.write(entry)
            self.packets += 1
            self.bytes += len(entry)
            now = time.monotonic()
            if now - self._last_flush >= self._flush_interval_s:
                self._file.flush()
                self._last_flush = now

    def flush(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.flush()

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class TlogTap:
    """Records every packet a pymavlink connection receives and sends into a tlog.

    Received packets are taken from the parser's callback (``conn.mav.set_callback``), which
    sees every packet that parses whatever the transport (UDP, TCP, serial); corrupt bytes are
    not packets and are not recorded. Sent ones come from the send callback (every
    ``conn.mav.send`` / ``*_send`` call). Callbacks already set are kept and still called;
    ``detach()`` restores them.
    """

    def __init__(self, conn: Any, tlog: TlogWriter) -> None:
        self.conn = conn
        self.tlog = tlog
        self.received = 0
        self.sent = 0
        mav = conn.mav
        self._saved_recv = (mav.callback, mav.callback_args, mav.callback_kwargs)
        self._saved_send = (mav.send_callback, mav.send_callback_args, mav.send_callback_kwargs)
        mav.set_callback(self._on_receive)
        mav.set_send_callback(self._on_send)

    def _on_receive(self, msg: Any) -> None:
        if msg.get_type() != "BAD_DATA":
            self.received += 1
            self.tlog.write_packet(msg.get_msgbuf())
        callback, args, kwargs = self._saved_recv
        if callback is not None:
            callback(msg, *args, **kwargs)

    def _on_send(self, msg: Any) -> None:
        self.sent += 1
        self.tlog.write_packet(msg.get_msgbuf())
        callback, args, kwargs = self._saved_send
        if callback is not None:
            callback(msg, *args, **kwargs)

    def detach(self) -> None:
        """Stop recording; the connection's own callbacks are back as they were."""
        mav = self.conn.mav  # may be a new object since (pymavlink switches v1 -> v2)
        mav.callback, mav.callback_args, mav.callback_kwargs = self._saved_recv
        mav.send_callback, mav.send_callback_args, mav.send_callback_kwargs = self._saved_send


class MavlinkRecorder:
    """Reads a MAVLink connection on its own thread and records it into a tlog.

    ``heartbeat=True`` sends a GCS HEARTBEAT once a second (recorded too): needed for links
    where the vehicle learns the tool's address from what the tool sends (``udpout:``,
    ``tcp:``). A passive recorder (the default) does not count as a ground station for the
    vehicle's link-loss failsafe, so stopping it cannot trigger one.
    """

    def __init__(
        self,
        address: str,
        tlog_path: str | os.PathLike,
        *,
        heartbeat: bool = False,
        source_system: int = GCS_SYSTEM,
        source_component: int = GCS_COMPONENT,
    ) -> None:
        self.address = address
        self.heartbeat = heartbeat
        self.conn = open_mavlink(
            address, source_system=source_system, source_component=source_component
        )
        self.tlog = TlogWriter(tlog_path)
        self.tap = TlogTap(self.conn, self.tlog)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink-recorder", daemon=True)
        self.error = ""

    @property
    def received(self) -> int:
        return self.tap.received

    @property
    def sent(self) -> int:
        return self.tap.sent

    def start(self) -> MavlinkRecorder:
        self._thread.start()
        return self

    def _run(self) -> None:
        next_beat = 0.0
        while not self._stop.is_set():
            if self.heartbeat and time.monotonic() >= next_beat:
                next_beat = time.monotonic() + 1.0
                try:
                    self.conn.mav.heartbeat_send(
                        mavutil.mavlink.MAV_TYPE_GCS,
                        mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                        0,
                        0,
                        mavutil.mavlink.MAV_STATE_ACTIVE,
                    )
                except OSError:
                    pass  # udpin before any peer wrote to us: nobody to send to yet
            try:
                # Drain everything that is there, then wait on the socket.
                while self.conn.recv_msg() is not None:
                    pass
                self.conn.select(0.1)
            except OSError as exc:
                if self._stop.is_set():
                    break
                self.error = str(exc)
                time.sleep(0.1)

    def stop(self) -> None:
        """Stop reading, close the link and the tlog (idempotent)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.tap.detach()
        try:
            self.conn.close()
        except OSError:
            pass
        self.tlog.close()
