"""The MAVLink dialect the vehicle speaks: pymavlink's generated ``development`` dialect
(common.xml and standard.xml plus the development additions), MAVLink 2 framing, plus the two
common messages this pymavlink release does not generate (PROTOCOL_VERSION 300, which QGC
requests on connect, and COMMAND_CANCEL 80).

Those two are defined here from their XML field lists: the CRC_EXTRA byte is computed with the
MAVLink algorithm (so no magic number is copied), and a test checks it against the values
published with the definitions.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import development as mavlink

__all__ = ["mavlink", "ExtraMessage", "EXTRA_MESSAGES", "crc_extra", "PROTOCOL_VERSION",
           "COMMAND_CANCEL", "decode_extra"]

_TYPE_FORMATS = {
    "uint8_t": "B", "int8_t": "b", "uint16_t": "H", "int16_t": "h", "uint32_t": "I",
    "int32_t": "i", "uint64_t": "Q", "int64_t": "q", "float": "f", "double": "d", "char": "s",
}
_TYPE_SIZES = {"uint8_t": 1, "int8_t": 1, "char": 1, "uint16_t": 2, "int16_t": 2,
               "uint32_t": 4, "int32_t": 4, "float": 4, "uint64_t": 8, "int64_t": 8, "double": 8}


def crc_extra(name: str, fields: list[tuple[str, str, int]]) -> int:
    """CRC_EXTRA of a message definition: X.25 CRC over the name and the (wire-ordered) base
    fields' types and names, folded to one byte (the MAVLink generator's algorithm)."""
    crc = mavlink.x25crc((name + " ").encode())
    for ftype, fname, alen in _wire_order(fields):
        crc.accumulate((ftype + " ").encode())
        crc.accumulate((fname + " ").encode())
        if alen > 1:
            crc.accumulate(bytes([alen]))
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


def _wire_order(fields: list[tuple[str, str, int]]) -> list[tuple[str, str, int]]:
    """Fields sorted by element size, largest first, stable (MAVLink wire order)."""
    return sorted(fields, key=lambda f: -_TYPE_SIZES[f[0]])


@dataclass(frozen=True)
class ExtraMessage:
    """A message definition pymavlink lacks: id, name and base fields (type, name, array)."""

    msg_id: int
    name: str
    fields: tuple[tuple[str, str, int], ...]

    @property
    def crc_extra(self) -> int:
        return crc_extra(self.name, list(self.fields))

    @property
    def _struct(self) -> struct.Struct:
        fmt = "<"
        for ftype, _n, alen in _wire_order(list(self.fields)):
            code = _TYPE_FORMATS[ftype]
            fmt += (f"{alen}s" if ftype == "char" else code * alen) if alen > 1 else code
        return struct.Struct(fmt)

    def encode(self, **values: object) -> mavlink.MAVLink_message:
        """A message object that ``MAVLink.send`` packs like any generated one."""
        return _ExtraInstance(self, values)

    def decode_payload(self, payload: bytes) -> dict[str, object]:
        st = self._struct
        data = st.unpack(bytes(payload[: st.size]).ljust(st.size, b"\0"))
        out: dict[str, object] = {}
        i = 0
        for ftype, fname, alen in _wire_order(list(self.fields)):
            if alen > 1 and ftype != "char":
                out[fname] = list(data[i : i + alen])
                i += alen
            else:
                out[fname] = data[i]
                i += 1
        return out


class _ExtraInstance(mavlink.MAVLink_message):
    def __init__(self, definition: ExtraMessage, values: dict[str, object]) -> None:
        super().__init__(definition.msg_id, definition.name)
        self._definition = definition
        self._fieldnames = [f[1] for f in definition.fields]
        for ftype, fname, alen in definition.fields:
            default: object = [0] * alen if alen > 1 and ftype != "char" else 0
            setattr(self, fname, values.get(fname, default))

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        d = self._definition
        flat: list[object] = []
        for ftype, fname, alen in _wire_order(list(d.fields)):
            v = getattr(self, fname)
            if alen > 1 and ftype != "char":
                flat.extend(v)
            else:
                flat.append(v)
        return self._pack(mav, d.crc_extra, d._struct.pack(*flat), force_mavlink1=force_mavlink1)


PROTOCOL_VERSION = ExtraMessage(
    300,
    "PROTOCOL_VERSION",
    (("uint16_t", "version", 1), ("uint16_t", "min_version", 1), ("uint16_t", "max_version", 1),
     ("uint8_t", "spec_version_hash", 8), ("uint8_t", "library_version_hash", 8)),
)
COMMAND_CANCEL = ExtraMessage(
    80,
    "COMMAND_CANCEL",
    (("uint8_t", "target_system", 1), ("uint8_t", "target_component", 1),
     ("uint16_t", "command", 1)),
)
EXTRA_MESSAGES = {m.msg_id: m for m in (PROTOCOL_VERSION, COMMAND_CANCEL)
                  if m.msg_id not in mavlink.mavlink_map}


def decode_extra(frame: bytes) -> tuple[ExtraMessage, dict[str, object]] | None:
    """Decode a complete MAVLink 2 frame of one of the extra messages, checking its CRC; None
    if it is not one of them or the CRC is wrong."""
    if len(frame) < 12 or frame[0] != 0xFD:
        return None
    msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    definition = EXTRA_MESSAGES.get(msg_id)
    if definition is None:
        return None
    plen = frame[1]
    signed = 13 if frame[2] & 0x01 else 0
    if len(frame) != 10 + plen + 2 + signed:
        return None
    crc = mavlink.x25crc(bytes(frame[1 : 10 + plen]))
    crc.accumulate(bytes([definition.crc_extra]))
    if struct.unpack_from("<H", frame, 10 + plen)[0] != crc.crc:
        return None
    return definition, definition.decode_payload(frame[10 : 10 + plen])

#: MAV_RESULT values of current common.xml that this pymavlink release lacks.
MAV_RESULT_CANCELLED = getattr(mavlink, "MAV_RESULT_CANCELLED", 6)
MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME = getattr(
    mavlink, "MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME", 9)
