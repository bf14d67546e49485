"""A writer of PX4's ULog format (version 1), from scratch: the 16-byte header, the flag bits,
then format, info and parameter messages (the definitions), then subscriptions, data and
logged messages in time order. Every record is little-endian and packed, as the format says.

``write_ulog`` takes each topic as ``TopicSamples`` (its timestamps and a column per field) or
as a numpy structured array of the topic's ``Topic.dtype``. Every topic's data messages are
built in place in one buffer, each field by one vectorised assignment into a structured view
whose dtype holds the message header too (``Topic.message_dtype``); all messages are merged by
timestamp with one sort and one compiled gather, and written with one write: a log of a
million samples costs milliseconds of Python, not a loop per sample.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit

MAGIC = b"ULog\x01\x12\x35"
FILE_VERSION = 1
#: The numpy type of each ULog scalar type (``char`` arrays become fixed-size byte strings).
TYPES: dict[str, str] = {
    "int8_t": "i1", "uint8_t": "u1", "int16_t": "<i2", "uint16_t": "<u2",
    "int32_t": "<i4", "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8",
    "float": "<f4", "double": "<f8", "bool": "?", "char": "S1",
}
_MAX_SIZE = 0xFFFF  # a message's size field is a uint16
#: The message header's fields in ``Topic.message_dtype`` (no topic field starts with "_").
_HEADER = (("_msg_size", "<u2"), ("_msg_type", "u1"), ("_msg_id", "<u2"))
_FILL_ROWS = 4096  #: rows of data messages filled at a time (some 100-500 kB)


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

    @property
    def message_dtype(self) -> np.dtype:
        """One data message of a sample: the message header (size, 'D', msg id), then the
        record."""
        return np.dtype([*_HEADER, *self._parts()])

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


def _fill_messages(messages: np.ndarray, msg_id: int, samples: TopicSamples) -> None:
    """The data messages of one topic, written into ``messages`` (of its ``message_dtype``):
    every byte once, one assignment (and cast) per field and block of ``_FILL_ROWS`` rows
    (a block stays in the cache while its fields are written one after the other; a whole
    topic at a time crossed all of it once per field: 1.3-1.5x the time)."""
    body = samples.topic.dtype.itemsize
    if 2 + body > _MAX_SIZE:
        raise ValueError(f"a record of {body} bytes is too long for ULog")
    columns: dict[str, object] = {"_msg_size": 2 + body, "_msg_type": ord("D"),
                                  "_msg_id": msg_id, "timestamp": samples.t_us}
    for name in (samples.topic.dtype.names or ())[1:]:
        value = samples.columns.get(name)
        # a field not given is zero bytes (0 as a char array would be the text "0")
        columns[name] = np.zeros((), messages.dtype[name].base) if value is None else value
    # a value per sample has one more dimension than the field (a scalar or an array field)
    per_sample = {name: np.ndim(value) > messages.dtype[name].ndim
                  for name, value in columns.items()}
    for start in range(0, len(messages), _FILL_ROWS):
        stop = start + _FILL_ROWS
        block = messages[start:stop]
        for name, value in columns.items():
            block[name] = value[start:stop] if per_sample[name] else value  # type: ignore[index]


@njit(cache=True, nogil=True)
def _gather(out: np.ndarray, src: np.ndarray, src_offsets: np.ndarray, sizes: np.ndarray,
            order: np.ndarray) -> None:
    """The messages of ``src`` (at ``src_offsets``, ``sizes`` bytes) into ``out`` one after
    the other in ``order``: ``out`` is written once front to back (scattering each topic's
    messages over it instead crossed the whole file once per topic: 1.5-2x the time)."""
    pos = 0
    for j in order:
        start, size = src_offsets[j], sizes[j]
        out[pos : pos + size] = src[start : start + size]
        pos += size


def _log_message(m: LogMessage) -> bytes:
    if not 0 <= m.level <= 7:
        raise ValueError(f"log level {m.level} is not 0..7")
    return _message(b"L", struct.pack("<BQ", ord("0") + m.level, m.t_us) + m.text.encode())


def _data(topics: Sequence[TopicSamples], logs: Sequence[LogMessage]) -> np.ndarray:
    """Every data and logged message, interleaved by timestamp (stable: equal times keep the
    order of the topics, then of the logs)."""
    sizes_of = [5 + s.topic.dtype.itemsize for s in topics]
    counts = [len(s.t_us) for s in topics]
    logged = [_log_message(m) for m in logs]
    total = sum(n * size for n, size in zip(counts, sizes_of, strict=True))
    src = np.empty(total + sum(map(len, logged)), np.uint8)
    pos = 0
    for msg_id, (samples, n, size) in enumerate(zip(topics, counts, sizes_of, strict=True)):
        _fill_messages(src[pos:pos + n * size].view(samples.topic.message_dtype), msg_id, samples)
        pos += n * size
    for raw in logged:
        src[pos:pos + len(raw)] = np.frombuffer(raw, np.uint8)
        pos += len(raw)
    times = np.concatenate([np.asarray(s.t_us, np.uint64) for s in topics]
                           + [np.array([m.t_us for m in logs], np.uint64)])
    sizes = np.concatenate([np.repeat(np.array(sizes_of, np.int64), counts),
                            np.array([len(raw) for raw in logged], np.int64)])
    order = np.argsort(times, kind="stable")
    out = np.empty(src.size, np.uint8)
    _gather(out, src, np.cumsum(sizes) - sizes, sizes, order)
    return out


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
    data = _data(samples, logs)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(head)
            f.write(subscriptions)
            f.write(data.data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
