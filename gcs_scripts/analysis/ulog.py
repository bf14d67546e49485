"""A writer of PX4's ULog format (version 1), from scratch: the 16-byte header, the flag bits,
then format, info and parameter messages (the definitions), then subscriptions, data and
logged messages in time order. Every record is little-endian and packed, as the format says.

``write_ulog`` takes each topic as a numpy structured array whose dtype is the topic's
``Topic.dtype``: a topic's data messages are packed in one vectorised step (a message header
column in front of the records), and all messages are merged by timestamp with one sort, so a
log of a million samples costs milliseconds of Python, not a loop per sample.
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

    @property
    def dtype(self) -> np.dtype:
        """The packed little-endian record of one sample."""
        parts = []
        for type_name, field, count in self.fields:
            if type_name == "char":
                parts.append((field, f"S{max(count, 1)}"))
            elif count:
                parts.append((field, TYPES[type_name], (count,)))
            else:
                parts.append((field, TYPES[type_name]))
        return np.dtype(parts)

    def format_text(self) -> str:
        """The body of its format message: ``name:type field;type[n] field;...``."""
        parts = [f"{t}[{n}] {f}" if n else f"{t} {f}" for t, f, n in self.fields]
        return f"{self.name}:" + "".join(p + ";" for p in parts)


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


def _data_messages(msg_id: int, records: np.ndarray) -> np.ndarray:
    """The data messages of one topic, one row of bytes per sample."""
    body = records.dtype.itemsize
    if 2 + body > _MAX_SIZE:
        raise ValueError(f"a record of {body} bytes is too long for ULog")
    rows = np.empty((len(records), 5 + body), np.uint8)
    rows[:, :5] = np.frombuffer(struct.pack("<HBH", 2 + body, ord("D"), msg_id), np.uint8)
    rows[:, 5:] = np.ascontiguousarray(records).view(np.uint8).reshape(len(records), body)
    return rows


@njit(cache=True)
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


def _merge(chunks: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Interleave messages by timestamp (stable: equal times keep the order given).
    ``chunks`` are (timestamps, rows of message bytes) of equal-size messages."""
    if not chunks:
        return np.zeros(0, np.uint8)
    times = np.concatenate([t for t, _ in chunks])
    sizes = np.concatenate([np.full(len(t), rows.shape[1], np.int64) for t, rows in chunks])
    order = np.argsort(times, kind="stable")
    src = np.concatenate([rows.reshape(-1) for _, rows in chunks])
    out = np.empty(src.size, np.uint8)
    _gather(out, src, np.cumsum(sizes) - sizes, sizes, order)
    return out


def write_ulog(
    path: str | os.PathLike,
    topics: Sequence[tuple[Topic, np.ndarray]],
    *,
    info: Mapping[str, str | int | float] | None = None,
    params: Mapping[str, int | float] | None = None,
    logs: Iterable[LogMessage] = (),
    start_us: int | None = None,
) -> Path:
    """Write a ULog file: every (topic, records) pair subscribed once (multi id 0) and its
    records logged as data messages; ``info`` and ``params`` in the definitions; ``logs`` as
    logged messages. The file goes through a temporary name and a rename, so a reader never
    sees half of it. ``start_us`` defaults to the earliest timestamp."""
    path = Path(path)
    logs = list(logs)
    for topic, records in topics:
        if records.dtype != topic.dtype:
            raise ValueError(f"topic {topic.name!r}: records have dtype {records.dtype}, "
                             f"expected {topic.dtype}")
    if start_us is None:
        firsts = [int(r["timestamp"].min()) for _, r in topics if len(r)]
        firsts += [m.t_us for m in logs]
        start_us = min(firsts, default=0)
    head = _definitions(start_us, (t for t, _ in topics), info or {}, params or {})
    subscriptions = b"".join(
        _message(b"A", struct.pack("<BH", 0, msg_id) + topic.name.encode())
        for msg_id, (topic, _) in enumerate(topics)
    )
    chunks = [(records["timestamp"], _data_messages(msg_id, records))
              for msg_id, (topic, records) in enumerate(topics)]
    for m in logs:
        if not 0 <= m.level <= 7:
            raise ValueError(f"log level {m.level} is not 0..7")
        body = struct.pack("<BQ", ord("0") + m.level, m.t_us) + m.text.encode()
        row = np.frombuffer(_message(b"L", body), np.uint8)[None, :]
        chunks.append((np.array([m.t_us], np.uint64), row))
    data = _merge(chunks)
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
