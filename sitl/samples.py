"""Building the binary records of the state bus (layouts in ``autopilot.wire.RECORDS``) from
the plant and the autopilot. One builder serves the Zenoh bus and the offline recorder, so a
capture and an offline run hold the same bytes.

Filling a numpy structured record field by field costs about a microsecond a field; these run
every tick, so each record is a preallocated byte buffer with float64 views onto its fields and
``struct`` packers for the rest, all derived from the layouts (no offset is written here).
"""

from __future__ import annotations

import struct

import numpy as np

from autopilot.vehicle import Autopilot
from autopilot.wire import RECORDS, SEQ_MODULUS
from sitl.plant import Plant

RECORDS_OFFSETS = {t: {n: dt.fields[n][1] for n in dt.names} for t, dt in RECORDS.items()}
#: struct codes of the little-endian field types the records use
_CODES = {"<u8": "Q", "<u4": "I", "<u2": "H", "|u1": "B", "<i8": "q", "<f8": "d", "<f4": "f"}


def packer(topic: str, *names: str) -> struct.Struct:
    """A ``struct`` of the consecutive fields ``names`` of ``topic``'s record."""
    dt, codes = RECORDS[topic], ["<"]
    for name in names:
        ft = dt.fields[name][0]
        base = ft.base if ft.subdtype else ft
        code = f"{base.itemsize}s" if base.kind == "S" else _CODES[base.str]
        codes.append(code * int(np.prod(ft.shape)))
    return struct.Struct("".join(codes))


_HEADER = packer("state", "t_us", "seq")  # the start of every record


class _Record:
    def __init__(self, topic: str) -> None:
        self.topic = topic
        dt = RECORDS[topic]
        self.buf = np.zeros(dt.itemsize, dtype=np.uint8)
        self.mem = memoryview(self.buf)  # type: ignore[arg-type]
        self.seq = 0

    def floats(self, first_field: str, last_field: str) -> np.ndarray:
        """A float64 view of the fields from ``first_field`` to ``last_field`` (all float64)."""
        dt = RECORDS[self.topic]
        start = RECORDS_OFFSETS[self.topic][first_field]
        end = RECORDS_OFFSETS[self.topic][last_field] + dt.fields[last_field][0].itemsize
        return self.buf[start:end].view("<f8")

    def offset(self, field: str) -> int:
        return RECORDS_OFFSETS[self.topic][field]

    def stamp(self, t_us: int) -> None:
        _HEADER.pack_into(self.mem, 0, t_us, self.seq)
        self.seq = (self.seq + 1) % SEQ_MODULUS

    def bytes(self) -> bytes:
        return self.buf.tobytes()


class SampleBuilder:
    """Records of one vehicle; sequence numbers count per topic from 0, every sample made
    whether built or skipped (``skip``)."""

    def __init__(self, plant: Plant, autopilot: Autopilot) -> None:
        self.plant, self.autopilot = plant, autopilot
        self._state = _Record("state")
        self._state_f = self._state.floats("pos", "omega")
        self._ref = _Record("reference")
        self._ref_f = self._ref.floats("pos", "sigma")
        self._ref_tail = self._ref.offset("config")  # config, mode, sub_mode: one byte each
        self._ctl = _Record("control")
        self._ctl_f = self._ctl.floats("u", "servo_v")
        self._ctl_sat = self._ctl.offset("saturation")
        self._est = _Record("estimate")
        self._est_f = self._est.floats("correction", "integral")
        self._timing = _Record("timing")
        self._timing_tail = packer("timing", "lag_us", "overruns", "step_us", "speed",
                                   "mav_over_budget")
        self._timing_at = self._timing.offset("lag_us")
        self._event = _Record("event")
        self._event_tail = packer("event", "kind", "value", "text")
        self._event_at = self._event.offset("kind")
        self._text_len = RECORDS["event"].fields["text"][0].itemsize
        self._records = {r.topic: r for r in (self._state, self._ref, self._ctl, self._est,
                                               self._timing, self._event)}

    def state(self, t_us: int) -> bytes:
        """The plant's state, stamped ``t_us`` (the time it holds)."""
        s, f = self.plant.state, self._state_f
        f[0:12] = s[0:12]
        f[12:16] = s[16:20]
        f[16:20] = s[12:16]
        self._state.stamp(t_us)
        return self._state.bytes()

    def reference(self) -> bytes:
        """The reference of the autopilot's last step, stamped with that step's time."""
        ap = self.autopilot
        f = self._ref_f
        f[0:11] = ap.last.ref[0:11]
        f[11:15] = ap.morphing.sigma_setpoint
        tail = self._ref.buf
        tail[self._ref_tail] = ap.morphing.target_config
        tail[self._ref_tail + 1] = ap.mode[0]
        tail[self._ref_tail + 2] = ap.mode[1]
        self._ref.stamp(ap.last.t_us)
        return self._ref.bytes()

    def control(self) -> bytes:
        ap = self.autopilot
        last, diag, f = ap.last, ap.controller.diag, self._ctl_f
        f[0:4] = last.u
        f[4:9] = diag[0:5]  # ux, uy, desired roll, pitch, yaw
        f[9:13] = last.omega_cmd
        f[13:17] = last.servo_v
        self._ctl.buf[self._ctl_sat] = last.saturation
        self._ctl.stamp(last.t_us)
        return self._ctl.bytes()

    def estimate(self) -> bytes:
        ap = self.autopilot
        self._est_f[:] = ap.controller.diag[5:17]
        self._est.stamp(ap.last.t_us)
        return self._est.bytes()

    def skip(self, topics: tuple[str, ...] = ("state", "reference", "control", "estimate"),
             count: int = 1) -> None:
        """Count ``count`` samples of ``topics`` that are not built (nobody listens), so that
        sequence numbers count samples made, and a gap in them is a sample lost."""
        for topic in topics:
            rec = self._records[topic]
            rec.seq = (rec.seq + count) % SEQ_MODULUS

    def timing(self, t_us: int, lag_us: int, overruns: int, step_us: float, speed: float,
               over_budget: int = 0) -> bytes:
        self._timing_tail.pack_into(self._timing.mem, self._timing_at, lag_us, overruns, step_us,
                                    speed, over_budget % (1 << 32))
        self._timing.stamp(t_us)
        return self._timing.bytes()

    def event(self, t_us: int, kind: int, value: float, text: str) -> bytes:
        raw = text.encode("ascii", "replace")[: self._text_len]
        self._event_tail.pack_into(self._event.mem, self._event_at, kind, value, raw)
        self._event.stamp(t_us)
        return self._event.bytes()
