"""Building the binary records of the state bus (layouts in ``autopilot.wire.RECORDS``) from
the plant and the autopilot. One builder serves the Zenoh bus and the offline recorder, so a
capture and an offline run hold the same bytes.

Filling a numpy structured record field by field costs about a microsecond a field; these run
every tick, so each record is a preallocated byte buffer with float64 views onto its fields.
"""

from __future__ import annotations

import struct

import numpy as np

from autopilot.vehicle import Autopilot
from autopilot.wire import RECORDS
from sitl.plant import Plant

_HEADER = struct.Struct("<QI")  # t_us, seq: the start of every record


RECORDS_OFFSETS = {t: {n: dt.fields[n][1] for n in dt.names} for t, dt in RECORDS.items()}


class _Record:
    def __init__(self, topic: str) -> None:
        self.topic = topic
        dt = RECORDS[topic]
        self.buf = np.zeros(dt.itemsize, dtype=np.uint8)
        self.mem = memoryview(self.buf)  # type: ignore[arg-type]
        self.seq = 0

    def floats(self, first_field: str, count: int) -> np.ndarray:
        """A float64 view of ``count`` values starting at ``first_field``."""
        offset = RECORDS_OFFSETS[self.topic][first_field]
        return self.buf[offset: offset + 8 * count].view("<f8")

    def stamp(self, t_us: int) -> None:
        _HEADER.pack_into(self.mem, 0, t_us, self.seq)
        self.seq = (self.seq + 1) & 0xFFFFFFFF

    def bytes(self) -> bytes:
        return self.buf.tobytes()


class SampleBuilder:
    """Records of one vehicle; sequence numbers count per topic from 0."""

    def __init__(self, plant: Plant, autopilot: Autopilot) -> None:
        self.plant, self.autopilot = plant, autopilot
        self._state = _Record("state")
        self._state_f = self._state.floats("pos", 20)
        self._ref = _Record("reference")
        self._ref_f = self._ref.floats("pos", 15)
        self._ref_tail = RECORDS_OFFSETS["reference"]["config"]
        self._ctl = _Record("control")
        self._ctl_f = self._ctl.floats("u", 17)
        self._ctl_sat = RECORDS_OFFSETS["control"]["saturation"]
        self._est = _Record("estimate")
        self._est_f = self._est.floats("correction", 12)
        self._timing = _Record("timing")
        self._timing_tail = struct.Struct("<qIff")
        self._event = _Record("event")
        self._event_tail = struct.Struct("<Hd64s")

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

    def timing(self, t_us: int, lag_us: int, overruns: int, step_us: float, speed: float) -> bytes:
        self._timing_tail.pack_into(self._timing.mem, 12, lag_us, overruns, step_us, speed)
        self._timing.stamp(t_us)
        return self._timing.bytes()

    def event(self, t_us: int, kind: int, value: float, text: str) -> bytes:
        raw = text.encode("ascii", "replace")[:64]
        self._event_tail.pack_into(self._event.mem, 12, kind, value, raw)
        self._event.stamp(t_us)
        return self._event.bytes()
