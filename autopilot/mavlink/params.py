"""The PARAM protocol over the vehicle's parameter tables.

One fixed, ordered list (indices 0..N-1, constant ``param_count``): the autopilot's own table
(controller gains, morphing settings), the flight-mode table (PX4 names), and the PX4
parameters ground stations read to decide that the vehicle is set up (QGC's airframe and
sensor pages, battery indicator). Values are REAL32, or INT32 encoded byte-wise as PX4 does
(all of QGC, MAVSDK and MAVProxy decode byte-wise for a PX4 autopilot).

PARAM_SET always answers with the value now in effect: the new one, or the old one with a
STATUSTEXT saying why the new one was refused, preceded by a PARAM_ERROR (MAVLink's
parameter error: value out of range, read-only, no such parameter) that MAVSDK reports as
that refusal. Every accepted change, from whichever client or
from the vehicle itself, is broadcast as PARAM_VALUE on every link.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Callable

from autopilot.mavlink.dialect import mavlink
from autopilot.mavlink.link import Link
from autopilot.params import ParamSpec, ParamTable

REAL32, INT32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32
_INT_TYPES = {mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_INT8,
              mavlink.MAV_PARAM_TYPE_UINT16, mavlink.MAV_PARAM_TYPE_INT16,
              mavlink.MAV_PARAM_TYPE_UINT32, mavlink.MAV_PARAM_TYPE_INT32}
#: PARAM_VALUEs sent per link per service call while a list is streaming.
LIST_BURST = 25
#: INT32 values whose bit pattern is a signalling NaN as float32 do not survive a Python
#: float (it quiets them); integer parameters must stay clear of these ranges.
_SNAN_RANGES = ((2139095041, 2143289343), (-8388607, -4194305))


def identity_specs(sysid: int) -> tuple[ParamSpec, ...]:
    """PX4-named parameters clients read; read-only (lo == hi) where writing makes no sense
    here. Sensor ids are those PX4 SITL reports, so QGC shows the sensors as calibrated."""
    ro = "read-only on this vehicle"
    return (
        ParamSpec("MAV_SYS_ID", sysid, sysid, sysid, "", f"system id ({ro}; --instance)",
                  integer=True),
        ParamSpec("MAV_TYPE", mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_TYPE_QUADROTOR,
                  mavlink.MAV_TYPE_QUADROTOR, "", f"vehicle type, quadrotor ({ro})",
                  integer=True),
        ParamSpec("SYS_AUTOSTART", 4001, 4001, 4001, "",
                  f"airframe id (PX4 generic quadrotor x; {ro})", integer=True),
        ParamSpec("SYS_HITL", 0, 0, 0, "", f"hardware in the loop ({ro})", integer=True),
        ParamSpec("CAL_ACC0_ID", 1310988, 1310988, 1310988, "", f"accelerometer id ({ro})",
                  integer=True),
        ParamSpec("CAL_GYRO0_ID", 1310988, 1310988, 1310988, "", f"gyroscope id ({ro})",
                  integer=True),
        ParamSpec("CAL_MAG0_ID", 197388, 197388, 197388, "", f"magnetometer id ({ro})",
                  integer=True),
        ParamSpec("SENS_BOARD_ROT", 0, 0, 0, "", f"board rotation ({ro})", integer=True),
        ParamSpec("COM_RC_IN_MODE", 1, 0, 4, "",
                  "manual control source (PX4 numbering; sticks come over MAVLink)",
                  integer=True),
        ParamSpec("BAT1_N_CELLS", 4, 4, 4, "", f"battery cells ({ro})", integer=True),
        ParamSpec("BAT1_CAPACITY", 5000.0, 5000.0, 5000.0, "mAh", f"battery capacity ({ro})"),
        ParamSpec("BAT_LOW_THR", 0.15, 0.12, 0.5, "", "low battery warning threshold"),
        ParamSpec("BAT_CRIT_THR", 0.07, 0.05, 0.5, "", "critical battery threshold"),
        ParamSpec("BAT_EMERGEN_THR", 0.05, 0.03, 0.5, "", "emergency battery threshold"),
        ParamSpec("MAV_SIGN_CFG", 1, 0, 2, "",
                  "MAVLink signing while a key is set: 0 optional (unsigned accepted), 1 or 2 "
                  "required (PX4's numbering; no USB link here, so 1 = 2)", integer=True),
    )


def _float_bits_of_int(value: int) -> float:
    """The float whose bytes are the int32 ``value`` (PX4's byte-wise encoding)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def _int_of_float_bytes(raw: bytes) -> int:
    return struct.unpack("<i", raw)[0]


def _param_id(name: str) -> bytes:
    return name.encode("ascii")[:16]


def _decode_id(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.split(b"\0", 1)[0].decode("ascii", errors="replace")
    return raw.split("\0", 1)[0]


class ParamService:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET over ordered parameter tables."""

    def __init__(self, tables: list[ParamTable], links: list[Link],
                 text: Callable[[Link | None, str, int], None]) -> None:
        self.tables = tables
        self.links = links
        self.text = text
        self.entries: list[tuple[ParamTable, ParamSpec]] = []
        self.index: dict[str, int] = {}
        for table in tables:
            for spec in table.specs:
                if spec.name in self.index:
                    raise ValueError(f"parameter {spec.name} defined twice")
                if spec.integer:
                    for lo, hi in _SNAN_RANGES:
                        if spec.lo <= hi and spec.hi >= lo:
                            raise ValueError(f"{spec.name}: range overlaps the float32 sNaN "
                                             "patterns, byte-wise encoding would corrupt it")
                self.index[spec.name] = len(self.entries)
                self.entries.append((table, spec))
            table.subscribe(self._changed)
        self._queues: dict[int, deque[int]] = {}

    @property
    def count(self) -> int:
        return len(self.entries)

    def value_message(self, i: int) -> mavlink.MAVLink_param_value_message:
        table, spec = self.entries[i]
        value = table[spec.name]
        if spec.integer:
            return mavlink.MAVLink_param_value_message(
                _param_id(spec.name), _float_bits_of_int(int(value)), INT32, self.count, i)
        return mavlink.MAVLink_param_value_message(_param_id(spec.name), float(value), REAL32,
                                                   self.count, i)

    # -- handlers --------------------------------------------------------------------------

    def request_list(self, link: Link) -> None:
        self._queues[id(link)] = deque(range(self.count))

    def request_read(self, link: Link, msg: mavlink.MAVLink_param_request_read_message) -> None:
        if msg.param_index >= 0:
            if msg.param_index >= self.count:
                self.text(link, f"Param: no parameter with index {msg.param_index}",
                          mavlink.MAV_SEVERITY_WARNING)
                return
            link.send(self.value_message(msg.param_index))
            return
        name = _decode_id(msg.param_id)
        i = self.index.get(name)
        if i is None:
            self.text(link, f"Param: unknown parameter {name!r}", mavlink.MAV_SEVERITY_WARNING)
            return
        link.send(self.value_message(i))

    def set(self, link: Link, msg: mavlink.MAVLink_param_set_message) -> None:
        name = _decode_id(msg.param_id)
        i = self.index.get(name)
        if i is None:
            self.text(link, f"Param: unknown parameter {name!r}", mavlink.MAV_SEVERITY_WARNING)
            self._error(link, msg, -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        table, spec = self.entries[i]
        value = self._wire_value(msg)
        reason = table.set(name, value) if value is not None else \
            f"{name}: value not representable"
        if reason is not None:
            self.text(link, f"Param refused: {reason}", mavlink.MAV_SEVERITY_WARNING)
            self._error(link, msg, i, mavlink.MAV_PARAM_ERROR_READ_ONLY if spec.lo == spec.hi
                        else mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
            link.send(self.value_message(i))
        # an accepted value was broadcast by the table listener

    @staticmethod
    def _error(link: Link, msg: mavlink.MAVLink_param_set_message, index: int,
               error: int) -> None:
        """PARAM_ERROR to the client whose PARAM_SET failed: MAVSDK reports it as a refusal
        (value out of range, read-only, no such parameter) instead of waiting for a value
        that will not come; older clients read the PARAM_VALUE that follows."""
        link.send(mavlink.MAVLink_param_error_message(
            msg.get_srcSystem(), msg.get_srcComponent(), _param_id(_decode_id(msg.param_id)),
            index, error))

    def service(self, link: Link) -> None:
        """Stream the next part of a requested list on ``link``."""
        q = self._queues.get(id(link))
        if not q:
            return
        for _ in range(min(LIST_BURST, len(q))):
            link.send(self.value_message(q.popleft()))

    def streaming(self) -> bool:
        return any(self._queues.values())

    # -- internals -------------------------------------------------------------------------

    def _changed(self, name: str, _value: float) -> None:
        i = self.index.get(name)
        if i is None:
            return
        msg = self.value_message(i)
        for link in self.links:
            link.send(msg)

    @staticmethod
    def _wire_value(msg: mavlink.MAVLink_param_set_message) -> float | None:
        """The value PARAM_SET carries: INT types byte-wise from the raw payload (a Python
        float would corrupt signalling-NaN patterns), REAL32 as the float."""
        if msg.param_type in _INT_TYPES:
            buf = msg.get_msgbuf()
            header = 10 if buf and buf[0] == 0xFD else 6
            raw = bytes(buf[header : header + 4]).ljust(4, b"\0")
            return float(_int_of_float_bytes(raw))
        v = float(msg.param_value)
        return v if math.isfinite(v) else v
