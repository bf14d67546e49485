"""A writer of PX4's ULog format (version 1), from scratch: the 16-byte header, the flag bits,
then format, info and parameter messages (the definitions), then subscriptions, data and
logged messages in time order. Every record is little-endian and packed, as the format says.

``write_ulog`` takes each topic as ``TopicSamples`` (its timestamps and a column per field) or
as a numpy structured array of the topic's ``Topic.dtype``. The messages are merged by
timestamp first (a compiled merge of the topics' sorted times gives every message its offset
in the file); then the data section is filled a chunk at a time in one buffer that stays in
the cache, every field of every message copied straight to its place from its column (read
where it is when it already has the field's type, a record array's field included), and each
chunk written as it is filled: a log of a million samples is one pass over its bytes, not a
loop per sample nor intermediate copies of the whole log.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.typed import List
from numpy.lib.stride_tricks import as_strided

MAGIC = b"ULog\x01\x12\x35"
FILE_VERSION = 1
#: The numpy type of each ULog scalar type (``char`` arrays become fixed-size byte strings).
TYPES: dict[str, str] = {
    "int8_t": "i1", "uint8_t": "u1", "int16_t": "<i2", "uint16_t": "<u2",
    "int32_t": "<i4", "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8",
    "float": "<f4", "double": "<f8", "bool": "?", "char": "S1",
}
_MAX_SIZE = 0xFFFF  # a message's size field is a uint16
_CHUNK_BYTES = 1 << 18  #: the data section is filled and written this much at a time
_WORKERS = min(2, os.cpu_count() or 1)  #: threads that fill and write the chunks


@dataclass(frozen=True)
class Topic:
    """A logged message format: its name and its fields as (ULog type, name, array length,
    0 for a scalar). The first field is the uint64 ``timestamp`` in microseconds."""

    name: str
    fields: tuple[tuple[str, str, int], ...]

    def __post_init__(self) -> None:
        if not self.fields or self.fields[0][:2] != ("uint64_t", "timestamp"):
            raise ValueError(f"topic {self.name!r}: the first field must be uint64_t timestamp")
        for type_name, field, _count in self.fields:
            if type_name not in TYPES:
                raise ValueError(f"topic {self.name!r}: field {field!r} has unknown type "
                                 f"{type_name!r}")

    def _parts(self) -> list[tuple]:
        parts: list[tuple] = []
        for type_name, field, count in self.fields:
            if type_name == "char":
                parts.append((field, f"S{max(count, 1)}"))
            elif count:
                parts.append((field, TYPES[type_name], (count,)))
            else:
                parts.append((field, TYPES[type_name]))
        return parts

    @property
    def dtype(self) -> np.dtype:
        """The packed little-endian record of one sample."""
        return np.dtype(self._parts())

    def format_text(self) -> str:
        """The body of its format message: ``name:type field;type[n] field;...``."""
        parts = [f"{t}[{n}] {f}" if n else f"{t} {f}" for t, f, n in self.fields]
        return f"{self.name}:" + "".join(p + ";" for p in parts)


class TopicSamples(NamedTuple):
    """A topic's samples as columns: ``t_us`` the timestamps, ``columns`` a value per field
    (an array of one entry per sample, or one value for all); a field not given is 0."""

    topic: Topic
    t_us: np.ndarray
    columns: Mapping[str, object]


#: What ``write_ulog`` takes of a topic: its samples as columns, or as records of its dtype.
TopicData = TopicSamples | tuple[Topic, np.ndarray]


class LogMessage(NamedTuple):
    """A logged text message: ``level`` is the syslog/MAVLink severity 0 (emergency) .. 7."""

    t_us: int
    level: int
    text: str


def _message(kind: bytes, body: bytes) -> bytes:
    if len(body) > _MAX_SIZE:
        raise ValueError(f"ULog {kind.decode()} message of {len(body)} bytes is too long")
    return struct.pack("<HB", len(body), kind[0]) + body


def _key_value(type_name: str, key: str, value: bytes) -> bytes:
    type_key = f"{type_name} {key}".encode()
    if " " in key or not key or len(type_key) > 255:
        raise ValueError(f"ULog key {key!r} must be a non-empty word of under 255 characters")
    return bytes([len(type_key)]) + type_key + value


def _info(key: str, value: str | int | float) -> bytes:
    if isinstance(value, str):
        raw = value.encode()
        return _message(b"I", _key_value(f"char[{len(raw)}]", key, raw))
    if isinstance(value, int) and not isinstance(value, bool):
        return _message(b"I", _key_value("int32_t", key, struct.pack("<i", value)))
    return _message(b"I", _key_value("double", key, struct.pack("<d", float(value))))


def _parameter(name: str, value: int | float) -> bytes:
    # ULog parameters are int32 or float; PX4 (and MAVLink) keep ours as floats
    if isinstance(value, int) and not isinstance(value, bool):
        return _message(b"P", _key_value("int32_t", name, struct.pack("<i", value)))
    return _message(b"P", _key_value("float", name, struct.pack("<f", float(value))))


def _definitions(start_us: int, topics: Iterable[Topic], info: Mapping[str, str | int | float],
                 params: Mapping[str, int | float]) -> bytes:
    out = [MAGIC, bytes([FILE_VERSION]), struct.pack("<Q", start_us)]
    # flag bits: no compatible or incompatible feature used, no appended data
    out.append(_message(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0)))
    out.extend(_message(b"F", t.format_text().encode()) for t in topics)
    out.extend(_info(k, v) for k, v in info.items())
    out.extend(_parameter(k, v) for k, v in params.items())
    return b"".join(out)


def _samples(item: TopicData) -> TopicSamples:
    if isinstance(item, TopicSamples):
        unknown = set(item.columns) - set((item.topic.dtype.names or ())[1:])
        if unknown:
            raise ValueError(f"topic {item.topic.name!r} has no field {sorted(unknown)[0]!r} "
                             "(the timestamps are t_us, not a column)")
        return item
    topic, records = item
    if records.dtype != topic.dtype:
        raise ValueError(f"topic {topic.name!r}: records have dtype {records.dtype}, "
                         f"expected {topic.dtype}")
    return TopicSamples(topic, records["timestamp"],
                        {name: records[name] for name in (records.dtype.names or ())[1:]})


class _Plan(NamedTuple):
    """Where every data and logged message goes in the file's data section, and where its
    bytes come from, for ``_fill``: ``offsets`` the message starts (per topic, in row order,
    one topic after the other; a logged message is a topic of one row), ``rows`` each
    topic's first entry in ``offsets`` (and the end), ``fields`` a row (source, step, size,
    offset in the message) per field (the message header first), ``parts`` each topic's
    first row of ``fields`` (and the end), ``sources`` the bytes of each field's first
    sample, ``bounds`` the chunks the data is written in (whole messages each)."""

    offsets: np.ndarray
    rows: np.ndarray
    fields: np.ndarray
    parts: np.ndarray
    sources: List
    bounds: np.ndarray


def _source(value: object, field: np.dtype, n: int) -> tuple[np.ndarray, int]:
    """The bytes of a field's first sample, read-only, followed by the others ``step`` bytes
    apart (0: one value for all): a view of the column where it already has the field's type
    and byte layout (a record array's field), else the column cast as an assignment casts."""
    column = np.asarray(value)
    per_sample = column.ndim > field.ndim
    if column.dtype != field.base:
        column = column.astype(field.base)
    column = np.broadcast_to(column, ((n,) if per_sample else ()) + field.shape)
    if not per_sample or not n:
        return np.frombuffer(np.ascontiguousarray(column).tobytes(), np.uint8), 0
    inner = np.empty(field.shape, field.base).strides  # the field's own layout, C order
    if column.strides[0] < 0 or column.strides[1:] != inner:
        column = np.ascontiguousarray(column)
    step = column.strides[0]
    raw = column.reshape(n, -1).view(np.uint8)  # last axis contiguous: no copy
    span = (n - 1) * step + field.itemsize
    return as_strided(raw, shape=(span,), strides=(1,), writeable=False), step


def _plan(topics: Sequence[TopicSamples], logs: Sequence[LogMessage]) -> _Plan:
    """Every data message (topic ``i`` has msg id ``i``) and logged message in time order
    (stable: equal times keep the order of the topics, then of the logs)."""
    fields: list[tuple[int, int, int, int]] = []
    parts, counts, sizes_of, times_of = [0], [], [], []
    sources = List()

    def add(raw: np.ndarray, step: int, size: int, at: int) -> None:
        fields.append((len(sources), step, size, at))
        sources.append(raw)

    for msg_id, samples in enumerate(topics):
        dtype, n = samples.topic.dtype, len(samples.t_us)
        if 2 + dtype.itemsize > _MAX_SIZE:
            raise ValueError(f"a record of {dtype.itemsize} bytes is too long for ULog")
        columns = {"timestamp": samples.t_us, **samples.columns}
        t_us = np.asarray(samples.t_us)
        if n > 1 and not np.all(t_us[1:] >= t_us[:-1]):
            # a topic's rows in time order (stable), so that its messages follow its rows
            keep = np.argsort(t_us, kind="stable")
            columns = {k: v[keep] if np.ndim(v) > dtype[k].ndim else v  # type: ignore[index]
                       for k, v in columns.items()}
            t_us = t_us[keep]
        add(np.frombuffer(struct.pack("<HBH", 2 + dtype.itemsize, ord("D"), msg_id), np.uint8),
            0, 5, 0)
        for name in dtype.names or ():
            value = columns.get(name)
            # a field not given is zero bytes (0 as a char array would be the text "0")
            raw, step = _source(np.zeros((), dtype[name].base) if value is None else value,
                                dtype[name], n)
            add(raw, step, dtype[name].itemsize, 5 + dtype.fields[name][1])
        parts.append(len(fields))
        counts.append(n)
        sizes_of.append(5 + dtype.itemsize)
        times_of.append(t_us.astype(np.uint64, copy=False))
    # the logged messages, in time order (stable), are one group of the merge and each a
    # topic of one message for the fill
    logs = sorted(logs, key=lambda m: m.t_us)
    log_sizes = []
    for m in logs:
        raw = np.frombuffer(_log_message(m), np.uint8)
        add(raw, 0, raw.size, 0)
        parts.append(len(fields))
        log_sizes.append(raw.size)
    times = np.concatenate([*times_of, np.array([m.t_us for m in logs], np.uint64)])
    groups = np.cumsum([0, *counts, len(logs)])
    offsets, bounds = _merge(times, groups, np.array([*sizes_of, -1], np.int64),
                             np.array(log_sizes, np.int64), _CHUNK_BYTES)
    return _Plan(offsets, np.cumsum([0, *counts, *([1] * len(logs))]),
                 np.array(fields, np.int64).reshape(-1, 4), np.array(parts, np.int64), sources,
                 bounds)


@njit(cache=True, nogil=True)
def _merge(times: np.ndarray, groups: np.ndarray, sizes: np.ndarray, last_sizes: np.ndarray,
           chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """The offset of each message in the data section, the messages of group ``g`` (a topic)
    being ``times[groups[g]:groups[g + 1]]`` (sorted) of ``sizes[g]`` bytes each (the last
    group's of ``last_sizes``), merged by time (equal times in the order of the groups, then
    of the messages); and the offsets of the first messages at or after every ``chunk``
    bytes, with the end. A merge of the sorted groups (a few steps per time of the log):
    a third of the time of a stable sort of all the times."""
    k = groups.size - 1
    head = groups[:-1].copy()
    offsets = np.empty(times.size, np.int64)
    bounds = [0]
    pos, cut = 0, chunk
    while True:
        t, found = np.uint64(0), False
        for g in range(k):
            if head[g] < groups[g + 1] and (not found or times[head[g]] < t):
                t, found = times[head[g]], True
        if not found:
            break
        for g in range(k):
            h = head[g]
            while h < groups[g + 1] and times[h] == t:
                if pos >= cut:
                    bounds.append(pos)
                    cut = pos + chunk
                offsets[h] = pos
                pos += sizes[g] if sizes[g] >= 0 else last_sizes[h - groups[g]]
                h += 1
            head[g] = h
    if pos > 0:
        bounds.append(pos)
    return offsets, np.array(bounds, np.int64)


@njit(cache=True, nogil=True, inline="always")
def _copy(out: np.ndarray, at: np.uint64, src: np.ndarray, start: np.uint64, size: int) -> None:
    for b in range(size):
        out[at + np.uint64(b)] = src[start + np.uint64(b)]


@njit(cache=True, nogil=True)
def _fill(out: np.ndarray, start: int, offsets: np.ndarray, rows: np.ndarray,
          fields: np.ndarray, parts: np.ndarray, sources: List) -> None:
    """The messages that start in ``start .. start + out.size`` of the data section into
    ``out``: topic by topic, field by field (``out`` stays in the cache while it is written
    across). Unsigned indices: a signed one costs a test for negative indices on every byte
    (3x the time); the common sizes are copied by loops of a known length."""
    end = start + out.size
    for i in range(rows.size - 1):
        offs = offsets[rows[i]:rows[i + 1]]
        r0, r1 = np.searchsorted(offs, start), np.searchsorted(offs, end)
        for f in range(parts[i], parts[i + 1]):
            src = sources[fields[f, 0]]
            step, size, at = np.uint64(fields[f, 1]), fields[f, 2], fields[f, 3] - start
            if size == 8:
                for r in range(r0, r1):
                    _copy(out, np.uint64(offs[r] + at), src, np.uint64(r) * step, 8)
            elif size == 4:
                for r in range(r0, r1):
                    _copy(out, np.uint64(offs[r] + at), src, np.uint64(r) * step, 4)
            elif size == 1:
                for r in range(r0, r1):
                    out[np.uint64(offs[r] + at)] = src[np.uint64(r) * step]
            else:
                for r in range(r0, r1):
                    _copy(out, np.uint64(offs[r] + at), src, np.uint64(r) * step, size)


def _log_message(m: LogMessage) -> bytes:
    if not 0 <= m.level <= 7:
        raise ValueError(f"log level {m.level} is not 0..7")
    return _message(b"L", struct.pack("<BQ", ord("0") + m.level, m.t_us) + m.text.encode())


def _pwrite(fd: int, data: np.ndarray | bytes, at: int) -> None:
    view = memoryview(data)
    while view:  # a write may be partial
        done = os.pwrite(fd, view, at)
        view, at = view[done:], at + done


def _write_data(fd: int, at: int, plan: _Plan) -> None:
    """The data section at byte ``at`` of the file: its chunks filled and written in place by
    ``_WORKERS`` threads, each through its own buffer (the fill and the write release the
    GIL: on two cores the ULog takes half the time once the report beside it is done)."""
    bounds = plan.bounds.tolist()
    if len(bounds) < 2:
        return
    size = int(np.max(np.diff(plan.bounds)))
    workers = min(_WORKERS, len(bounds) - 1)

    def work(first: int) -> None:
        buffer = np.empty(size, np.uint8)
        for k in range(first, len(bounds) - 1, workers):  # the chunks in turn
            chunk = buffer[:bounds[k + 1] - bounds[k]]
            _fill(chunk, bounds[k], plan.offsets, plan.rows, plan.fields, plan.parts,
                  plan.sources)
            _pwrite(fd, chunk, at + bounds[k])

    if workers == 1:
        work(0)
        return
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for done in [pool.submit(work, first) for first in range(workers)]:
            done.result()


def write_ulog(
    path: str | os.PathLike,
    topics: Sequence[TopicData],
    *,
    info: Mapping[str, str | int | float] | None = None,
    params: Mapping[str, int | float] | None = None,
    logs: Iterable[LogMessage] = (),
    start_us: int | None = None,
) -> Path:
    """Write a ULog file: every topic subscribed once (multi id 0) and its samples logged as
    data messages; ``info`` and ``params`` in the definitions; ``logs`` as logged messages.
    The file goes through a temporary name and a rename, so a reader never sees half of it.
    ``start_us`` defaults to the earliest timestamp."""
    path = Path(path)
    logs = list(logs)
    samples = [_samples(item) for item in topics]
    if start_us is None:
        firsts = [int(np.min(s.t_us)) for s in samples if len(s.t_us)]
        firsts += [m.t_us for m in logs]
        start_us = min(firsts, default=0)
    head = _definitions(start_us, (s.topic for s in samples), info or {}, params or {})
    subscriptions = b"".join(
        _message(b"A", struct.pack("<BH", 0, msg_id) + s.topic.name.encode())
        for msg_id, s in enumerate(samples)
    )
    plan = _plan(samples, logs)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb", buffering=0) as f:
            _pwrite(f.fileno(), head + subscriptions, 0)
            _write_data(f.fileno(), len(head) + len(subscriptions), plan)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
