"""Run directories (docs/run-directory.md): the reader the report uses, the writer that the
offline run and the capture share, and the one check of a record schema (``check_schema``)
that both apply, to a directory's ``schema.json`` and to the schema a vehicle serves.

The reader decodes every stream with the directory's own ``schema.json``, never with the
in-process ``autopilot.wire.RECORDS``: a capture made by an older or newer writer is read by the
layout it was written with, and a record version this reader does not know is refused.
"""

from __future__ import annotations

import json
import math
import mmap
import os
import time
import warnings
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from autopilot import wire

MANIFEST_NAME = "manifest.json"
_IOV_MAX = 1024  #: buffers one writev takes (POSIX's least IOV_MAX)
SCHEMA_NAME = "schema.json"
STREAMS_DIR = "streams"
#: The topics the report needs; ``open_run`` checks them at once so a bad directory fails early.
REPORT_TOPICS: tuple[str, ...] = ("state", "reference", "control")


class RunDirError(Exception):
    """A run directory that cannot be read: the message names the path and, if any, the topic."""


class TruncatedStreamWarning(UserWarning):
    """A stream ends in the middle of a record (e.g. a capture cut by a signal); the whole records
    before the cut were loaded."""


def stream_path(run_dir: str | os.PathLike, topic: str) -> Path:
    """Where the samples of ``topic`` live inside a run directory."""
    return Path(run_dir) / STREAMS_DIR / f"{topic}.bin"


def _read_json(path: Path, what: str) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RunDirError(f"{path.parent}: no {path.name} ({what} missing)") from None
    except UnicodeDecodeError as exc:
        raise RunDirError(f"{path}: {what} is not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise RunDirError(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise RunDirError(f"{path}: {what} is not valid JSON ({exc})") from None


def check_schema(schema: Any, where: str | os.PathLike) -> dict[str, np.dtype]:
    """The dtype of each topic of a record schema (``autopilot.wire.schema()``'s layout), if
    it is one this reader decodes: a known record version, little-endian, every topic's layout
    well formed and starting with ``t_us`` and ``seq``. ``RunDirError`` naming ``where`` and
    the rule broken otherwise."""
    path = where
    if not isinstance(schema, dict) or "version" not in schema or "topics" not in schema:
        raise RunDirError(f"{path}: not a record schema (needs 'version' and 'topics')")
    version = schema["version"]
    if version != wire.RECORD_VERSION:
        raise RunDirError(
            f"{path}: record version {version!r} is not known to this reader "
            f"(it reads version {wire.RECORD_VERSION}); use a morphquad release of that version"
        )
    if schema.get("byte_order", "little") != "little":
        raise RunDirError(f"{path}: byte order {schema['byte_order']!r} is not supported")
    topics = schema["topics"]
    if not isinstance(topics, dict):
        raise RunDirError(f"{path}: 'topics' must map topic names to layouts")
    dtypes = {}
    for topic, layout in topics.items():
        try:
            dt = wire.dtype_from_schema(layout)
        except (KeyError, TypeError, ValueError) as exc:
            raise RunDirError(f"{path}: bad layout of topic {topic!r}: {exc}") from None
        for name in ("t_us", "seq"):
            if name not in (dt.names or ()):
                raise RunDirError(f"{path}: topic {topic!r} has no {name!r} field")
        dtypes[topic] = dt
    return dtypes


class Run:
    """A validated run directory: its manifest, its schema, and its streams loaded on demand."""

    def __init__(self, path: Path, manifest: dict, schema: dict, dtypes: dict[str, np.dtype],
                 streams: Mapping[str, np.ndarray] | None = None):
        """``streams``: records of some topics already in memory, used instead of their
        files."""
        self.path = path
        self.manifest = manifest
        self.schema = schema
        self.dtypes = dtypes
        self._streams: dict[str, np.ndarray] = dict(streams or {})
        self._joins: dict[tuple[str, ...], dict[str, np.ndarray]] = {}

    @classmethod
    def from_streams(cls, streams: dict[str, np.ndarray], manifest: dict | None = None) -> Run:
        """A run held in memory (no directory): its streams as arrays of their wire dtypes,
        e.g. an offline flight's records collected from its sink, read by the same report."""
        return cls(Path("<memory>"), dict(manifest or {}), {},
                   {t: a.dtype for t, a in streams.items()}, streams)

    def __repr__(self) -> str:
        return f"Run({str(self.path)!r})"

    @property
    def topics(self) -> tuple[str, ...]:
        """The topics the schema describes."""
        return tuple(self.dtypes)

    @property
    def label(self) -> str:
        """A short name for legends: the manifest's controller, else the directory name."""
        return str(self.manifest.get("controller") or self.path.name)

    def stream(self, topic: str) -> np.ndarray:
        """All whole records of ``topic`` as a numpy structured array (read once, then cached).

        A file that ends mid-record loads the whole records and warns with
        ``TruncatedStreamWarning``; a missing file or an unknown topic raises ``RunDirError``.
        """
        cached = self._streams.get(topic)
        if cached is not None:
            return cached
        if topic not in self.dtypes:
            raise RunDirError(
                f"{self.path}: topic {topic!r} is not in {SCHEMA_NAME} "
                f"(it has {', '.join(self.dtypes) or 'none'})"
            )
        dt = self.dtypes[topic]
        path = stream_path(self.path, topic)
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            raise RunDirError(f"{path}: stream file of topic {topic!r} is missing") from None
        count, trailing = divmod(size, dt.itemsize)
        if trailing:
            warnings.warn(
                f"{path}: topic {topic!r} ends with {trailing} trailing bytes "
                f"(a partial {dt.itemsize}-byte record); loaded the {count} whole records",
                TruncatedStreamWarning,
                stacklevel=2,
            )
        records = _mapped(path, dt, count) if count else np.zeros(0, dt)
        self._streams[topic] = records
        return records

    def field(self, topic: str, name: str) -> np.ndarray:
        """One field of a topic, with a clear error if this run's schema lacks it."""
        records = self.stream(topic)
        if name not in (records.dtype.names or ()):
            raise RunDirError(f"{self.path}: topic {topic!r} has no field {name!r} in its schema")
        return records[name]

    @property
    def incomplete(self) -> str:
        """'' for a finished run; else what is known of one whose writer never finished (a
        capture killed outright leaves ``complete: false`` and ``status: running``): the
        samples on disk, the simulated time they span, the samples missing by ``seq``."""
        m = self.manifest
        status = (m.get("capture") or {}).get("status") if isinstance(m.get("capture"),
                                                                         dict) else None
        if m.get("complete", True) is not False and status != "running":
            return ""
        known = []
        for topic in ("state", *(t for t in self.dtypes if t != "state")):
            try:
                records = self.stream(topic) if topic in self.dtypes else None
            except RunDirError:
                continue
            if records is None or not records.size:
                continue
            if topic == "state":
                t = records["t_us"]
                known.append(f"state {records.size} samples, t {t[0] / 1e6:.3f}.."
                             f"{t[-1] / 1e6:.3f} s, {self.lost_samples('state')} lost")
            else:
                known.append(f"{topic} {records.size}")
        started = (m.get("capture") or {}).get("started") if status else m.get("created")
        what = f"status {status!r}" if status else "complete: false"
        return (f"incomplete run ({what}: its writer never finished, killed?"
                + (f"; started {started}" if started else "") + "); on disk: "
                + (", ".join(known) or "no samples"))

    def lost_samples(self, topic: str) -> int:
        """Samples missing from a stream, from the gaps of its sequence numbers."""
        seq = self.stream(topic)["seq"].astype(np.int64)
        if seq.size < 2:
            return 0
        gaps = np.diff(seq) - 1
        return int(gaps[gaps > 0].sum())

    def join(self, topics: Iterable[str] = REPORT_TOPICS) -> dict[str, np.ndarray]:
        """The samples of several topics that share a ``t_us``, aligned row by row.

        The state after tick k is stamped (k+1) ms and the reference and control computed at
        tick k are stamped k ms, so equal ``t_us`` pairs a reference/control with the state it
        was computed from. Returns {topic: records} plus ``"t_us"``; all have the same length,
        sorted by time. A repeated ``t_us`` within a topic keeps its first sample.
        """
        key = tuple(topics)
        cached = self._joins.get(key)
        if cached is not None:
            return cached
        if not key:
            raise ValueError("join needs at least one topic")
        t_common: np.ndarray | None = None
        firsts: dict[str, tuple[np.ndarray, np.ndarray | None]] = {}
        for topic in key:
            # One pass over the records; the checks below read it contiguously.
            t_us = np.ascontiguousarray(self.field(topic, "t_us"))
            if np.all(t_us[1:] > t_us[:-1]):  # in order, no repeats (every offline run):
                t, first = t_us, None  # what np.unique gives, without its sort
            else:
                t, first = np.unique(t_us, return_index=True)
            firsts[topic] = (t, first)
            t_common = t if t_common is None else _intersect(t_common, t)
        assert t_common is not None
        joined: dict[str, np.ndarray] = {"t_us": t_common}
        for topic, (t, first) in firsts.items():
            start = int(np.searchsorted(t, t_common[0])) if t_common.size else 0
            if first is None and np.array_equal(t[start:start + t_common.size], t_common):
                # Consecutive records: a view of them, not a copy (a 60 s flight's three
                # topics are ~30 MB).
                joined[topic] = self.stream(topic)[start:start + t_common.size]
                continue
            rows = np.searchsorted(t, t_common)
            joined[topic] = self.stream(topic)[rows if first is None else first[rows]]
        self._joins[key] = joined
        return joined


def _mapped(path: Path, dtype: np.dtype, count: int) -> np.ndarray:
    """The first ``count`` records of a file, read-only, mapped from the page cache: no copy
    (a flight's streams just written are read without copying their ~35 MB once more)."""
    with open(path, "rb") as f:
        mapped = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    return np.frombuffer(mapped, dtype=dtype, count=count)


def _intersect(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The values common to the sorted, repeat-free ``a`` and ``b``: over the span both
    cover, two streams of the same ticks hold the same times (compared, no sort), else
    ``np.intersect1d``."""
    if a.size and b.size:
        lo, hi = max(a[0], b[0]), min(a[-1], b[-1])
        a_in = a[np.searchsorted(a, lo):np.searchsorted(a, hi, "right")]
        if np.array_equal(a_in, b[np.searchsorted(b, lo):np.searchsorted(b, hi, "right")]):
            return a_in
    return np.intersect1d(a, b, assume_unique=True)


def open_run(path: str | os.PathLike, require: Iterable[str] = REPORT_TOPICS) -> Run:
    """Validate a run directory and return it; the topics in ``require`` are loaded at once.

    Raises ``RunDirError`` (message naming the path and the topic) for: not a directory, no
    manifest, no or bad schema, an unknown record version, a missing stream file.
    """
    root = Path(path)
    if not root.exists():
        raise RunDirError(f"{root}: no such directory")
    if not root.is_dir():
        raise RunDirError(f"{root}: not a directory")
    if not (root / MANIFEST_NAME).is_file():
        raise RunDirError(f"{root}: not a run directory (no {MANIFEST_NAME})")
    manifest = _read_json(root / MANIFEST_NAME, "manifest")
    if not isinstance(manifest, dict):
        raise RunDirError(f"{root / MANIFEST_NAME}: the manifest must be a JSON object")
    schema = _read_json(root / SCHEMA_NAME, "record schema")
    run = Run(root, manifest, schema, check_schema(schema, root / SCHEMA_NAME))
    for topic in require:
        run.stream(topic)
    return run


def run_in_memory(manifest: dict, records: dict[str, bytes], schema: dict | None = None) -> Run:
    """A Run whose streams are raw bytes of whole records held in memory (a campaign's flight,
    never written), read by the same code as a directory; ``schema`` defaults to this
    morphquad's."""
    schema = wire.schema() if schema is None else schema
    dtypes = check_schema(schema, "<memory>")
    return Run(Path("<memory>"), manifest, schema, dtypes,
               {topic: np.frombuffer(data, dtype=dtypes[topic]) for topic, data in records.items()})


# --- writer ------------------------------------------------------------------------------------


def _jsonable(value: Any) -> Any:
    """json.dumps ``default``: numpy scalars and arrays, paths."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def strict_json(value: Any) -> Any:
    """Replace non-finite floats by None, so the file is strict JSON (NaN is not JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict_json(v) for v in value]
    return value


def write_json_atomic(path: str | os.PathLike, data: Any) -> Path:
    """Write ``data`` as JSON through a temporary file and a rename: a reader sees the old file or
    the whole new one, never half of it."""
    path = Path(path)
    plain = json.loads(json.dumps(data, default=_jsonable))  # numpy -> Python, once
    text = json.dumps(strict_json(plain), indent=1, allow_nan=False) + "\n"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def _write_all(f: Any, chunks: list[bytes | memoryview]) -> None:
    """``chunks`` to the unbuffered file ``f`` by one gathering write (never one per record,
    nor a copy of them joined first)."""
    views = [memoryview(c).cast("B") for c in chunks]
    while views:
        done = os.writev(f.fileno(), views[:_IOV_MAX])
        while views and done >= len(views[0]):  # a write may be partial
            done -= len(views.pop(0))
        if views and done:
            views[0] = views[0][done:]


class RunWriter:
    """Creates a run directory and appends records to its streams.

    ``write`` collects records in memory and hands them to the kernel in large chunks of whole
    records (never one syscall per record, never half a record); pending data also goes out
    every ``flush_interval_s`` of wall time, so a process killed by a signal keeps all but the
    last moments. ``close(manifest)`` flushes and writes ``manifest.json`` atomically; it is
    the manifest that makes the directory a run directory.

    ``manifest`` given at construction is written at once marked ``"complete": false`` so that
    even a run killed before ``close`` can be reported. ``schema`` is the layout of the records
    written (default: this morphquad's, ``autopilot.wire.schema()``; a capture gives the one
    the vehicle serves); it goes into ``schema.json``. ``run()`` opens the closed directory
    (its streams mapped from the page cache the writes just filled: an offline run's ULog and
    report read them without a copy).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        manifest: dict | None = None,
        *,
        schema: dict | None = None,
        chunk_bytes: int = 1 << 20,
        flush_interval_s: float = 0.5,
    ) -> None:
        self.path = Path(path)
        if (self.path / MANIFEST_NAME).exists() or any(
            p.stat().st_size for p in (self.path / STREAMS_DIR).glob("*.bin")
        ):
            raise RunDirError(f"{self.path}: already holds a run; choose a new directory")
        #: the directories this writer made, deepest first (``discard`` removes them)
        self._made = [d for d in (self.path / STREAMS_DIR, self.path, *self.path.parents)
                      if not d.exists()]
        (self.path / STREAMS_DIR).mkdir(parents=True, exist_ok=True)
        self._created = datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
        schema = wire.schema() if schema is None else schema
        self._dtype = check_schema(schema, self.path / SCHEMA_NAME)
        self._version = schema["version"]
        write_json_atomic(self.path / SCHEMA_NAME, schema)
        self._size = {t: dt.itemsize for t, dt in self._dtype.items()}
        # Unbuffered files: our own chunks are the buffer, so each write() is whole records.
        self._files = {t: open(stream_path(self.path, t), "ab", buffering=0) for t in self._dtype}
        self._pending: dict[str, list[bytes | memoryview]] = {t: [] for t in self._dtype}
        self._pending_bytes = 0
        self.counts: dict[str, int] = dict.fromkeys(self._dtype, 0)
        self._chunk_bytes = chunk_bytes
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self.closed = False
        if manifest is not None:
            self._write_manifest(manifest, complete=False)

    def write(
        self, topic: str, records: np.ndarray | np.void | bytes | bytearray | memoryview
    ) -> None:
        """Append whole records of ``topic``: a numpy array (or one ``np.void`` record) of its
        wire dtype, or raw bytes of whole records (e.g. Zenoh payloads). Bytes and read-only
        memoryviews are kept as they are (they cannot change), anything else is copied."""
        if self.closed:
            raise ValueError(f"{self.path}: writer is closed")
        size = self._size.get(topic)
        if size is None:
            raise ValueError(f"unknown topic {topic!r} (topics: {', '.join(self._dtype)})")
        if isinstance(records, np.ndarray | np.void):
            if records.dtype != self._dtype[topic]:
                raise ValueError(
                    f"topic {topic!r}: records have dtype {records.dtype}, "
                    f"expected {self._dtype[topic]} (the schema's)"
                )
            data: bytes | memoryview = records.tobytes()
        elif isinstance(records, bytes):
            data = records
        elif isinstance(records, memoryview) and records.readonly:
            data = records.cast("B")
        else:
            data = bytes(records)
        n, rest = divmod(len(data), size)
        if rest:
            raise ValueError(
                f"topic {topic!r}: {len(data)} bytes is not a whole number of {size}-byte records"
            )
        self._pending[topic].append(data)
        self.counts[topic] += n
        self._pending_bytes += len(data)
        if self._pending_bytes >= self._chunk_bytes or (
            time.monotonic() - self._last_flush >= self._flush_interval_s
        ):
            self.flush()

    def flush(self) -> None:
        """Hand all pending records to the kernel (they survive the process being killed)."""
        for topic, chunks in self._pending.items():
            if chunks:
                _write_all(self._files[topic], chunks)
                chunks.clear()
        self._pending_bytes = 0
        self._last_flush = time.monotonic()

    def _write_manifest(self, manifest: dict, complete: bool) -> None:
        doc = dict(manifest)
        doc.setdefault("record_version", self._version)
        doc.setdefault("created", self._created)
        doc["samples"] = {**dict(self.counts), **doc.get("samples", {})}
        doc["complete"] = complete
        write_json_atomic(self.path / MANIFEST_NAME, doc)

    def close(self, manifest: dict) -> Path:
        """Flush, close the streams and write ``manifest.json`` (atomically). The writer fills in
        ``record_version``, ``created`` and the per-topic ``samples`` counts unless given, and
        sets ``complete``. Returns the run directory."""
        if not self.closed:
            self.flush()
            for f in self._files.values():
                f.close()
            self.closed = True
        self._write_manifest(manifest, complete=True)
        return self.path

    def run(self) -> Run:
        """The closed run directory, as ``open_run`` reads it."""
        if not self.closed:
            raise ValueError(f"{self.path}: run() needs a closed writer")
        return open_run(self.path, require=())

    def abort(self) -> None:
        """Flush and close the streams without a final manifest (an interrupted run)."""
        if not self.closed:
            self.flush()
            for f in self._files.values():
                f.close()
            self.closed = True

    def discard(self) -> None:
        """Undo the directory of a run that failed to start: close and remove the files this
        writer made (streams, schema, manifest) and the directories it created if empty, so
        that the same ``--out`` can be used again."""
        self.abort()
        for p in (*(stream_path(self.path, t) for t in self._dtype), self.path / SCHEMA_NAME,
                  self.path / MANIFEST_NAME):
            p.unlink(missing_ok=True)
        for d in self._made:
            try:
                d.rmdir()
            except OSError:  # not empty (someone else's files) or gone: leave it
                break

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.abort()
