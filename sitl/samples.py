"""Building the binary records of the state bus (layouts in ``autopilot.wire.RECORDS``) from
the plant and the autopilot. One builder serves the Zenoh bus and the offline recorder, so a
capture and an offline run hold the same bytes.

The four 1 kHz records (state, reference, control, estimate) are filled by compiled kernels
(``fill_*``), one row of an array of the record's dtype each: the builder fills its one-row
arrays with them every tick, and the compiled whole-flight driver (``sitl.flight_kernel``)
fills the rows of a whole flight's arrays with the same kernels. The timing and event records
are rare: a preallocated byte buffer and ``struct`` packers derived from the layouts.

The metric samples (``MetricSamples``) are what the report's metrics read of a flight, one row
per tick: made from a run's joined records (``metric_samples``), or written by the flight itself
(``fill_metric_state`` and ``fill_metric_tick``) when its streams are not kept.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from autopilot.controllers.base import D_ATT, D_CORR, D_INT, D_UX, D_UY
from autopilot.estimation.kernel import X_BA, X_BG, X_LEN
from autopilot.io import EULER, POS, VEL
from autopilot.onboard import OUT_OMEGA, OUT_SAT, OUT_U
from autopilot.vehicle import Autopilot
from autopilot.wire import RECORDS, SEQ_MODULUS
from sitl.loop import TICK_US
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


@njit(cache=True)
def fill_state(recs: np.ndarray, i: int, t_us: int, seq: int, s: np.ndarray) -> None:
    """Row ``i`` of state records: the plant's state ``s`` (autopilot.io layout)."""
    r = recs[i]
    r.t_us, r.seq = t_us, seq
    for k in range(3):
        r.pos[k], r.vel[k], r.euler[k], r.rates[k] = s[k], s[3 + k], s[6 + k], s[9 + k]
    for k in range(4):
        r.sigma[k], r.omega[k] = s[16 + k], s[12 + k]


@njit(cache=True)
def fill_reference(recs: np.ndarray, i: int, t_us: int, seq: int, ref: np.ndarray,
                   sigma_setpoint: np.ndarray, config: int, mode: int, sub_mode: int) -> None:
    """Row ``i`` of reference records: the reference vector, the arm set points, the target
    configuration and the PX4 mode."""
    r = recs[i]
    r.t_us, r.seq = t_us, seq
    for k in range(3):
        r.pos[k], r.vel[k], r.acc[k] = ref[k], ref[3 + k], ref[6 + k]
    r.yaw, r.yaw_rate = ref[9], ref[10]
    for k in range(4):
        r.sigma[k] = sigma_setpoint[k]
    r.config, r.mode, r.sub_mode = config, mode, sub_mode


@njit(cache=True)
def fill_control(recs: np.ndarray, i: int, t_us: int, seq: int, out: np.ndarray,
                 diag: np.ndarray, servo_v: np.ndarray) -> None:
    """Row ``i`` of control records: U, rotor speed commands and saturation from the step's
    output block (autopilot.onboard OUT_*), ux, uy and the desired attitude from the
    controller's diagnostics, the servo voltages."""
    r = recs[i]
    r.t_us, r.seq = t_us, seq
    for k in range(4):
        r.u[k], r.omega_cmd[k], r.servo_v[k] = out[OUT_U + k], out[OUT_OMEGA + k], servo_v[k]
    r.ux, r.uy = diag[D_UX], diag[D_UY]
    for k in range(3):
        r.att_d[k] = diag[D_ATT + k]
    r.saturation = int(out[OUT_SAT])


@njit(cache=True)
def fill_estimate(recs: np.ndarray, i: int, t_us: int, seq: int, diag: np.ndarray) -> None:
    """Row ``i`` of estimate records: the controller's corrections and integrals."""
    r = recs[i]
    r.t_us, r.seq = t_us, seq
    for k in range(6):
        r.correction[k], r.integral[k] = diag[D_CORR + k], diag[D_INT + k]


#: The kinematics of a metric sample, each a block of a flight-long float64 array: the state
#: a tick started from (position, ZYX Euler angles, arm angles) and the reference position it
#: tracked; (first block, width). Blocks, not columns of rows: the metrics read each as a
#: contiguous (N, width) array.
MS_POS, MS_EULER, MS_SIGMA, MS_REF_POS = (0, 3), (3, 3), (6, 4), (10, 3)
MS_WIDTH = 13  #: floats of kinematics per sample


def _block(kin: np.ndarray, rows: int, where: tuple[int, int]) -> np.ndarray:
    first, width = where
    return kin[first * rows:(first + width) * rows].reshape(rows, width)


@dataclass(frozen=True)
class MetricSamples:
    """What the report's metrics read of a flight, one row per tick: the state stamped ``t``
    beside the reference and control stamped ``t`` (``Run.join``'s rows: each reference and
    control beside the state it was computed from). The control records are whole, so that a
    controller's ``unfiltered_tilt`` reads them by field name as it reads a run's."""

    pos: np.ndarray  #: (N, 3) state.pos [m]
    euler: np.ndarray  #: (N, 3) state.euler [rad]
    sigma: np.ndarray  #: (N, 4) state.sigma [rad]
    ref_pos: np.ndarray  #: (N, 3) reference.pos [m]
    control: np.ndarray  #: (N,) control records (``RECORDS["control"]``)

    @classmethod
    def of(cls, kin: np.ndarray, control: np.ndarray, rows: int | None = None) -> MetricSamples:
        """The first ``rows`` (default: all) samples held in ``kin`` (``MS_WIDTH`` floats a
        row of ``control``, in blocks) and ``control``."""
        capacity = len(control)
        rows = capacity if rows is None else rows
        return cls(*(_block(kin, capacity, b)[:rows]
                     for b in (MS_POS, MS_EULER, MS_SIGMA, MS_REF_POS)), control[:rows])

    @cached_property
    def columns(self) -> dict[str, np.ndarray]:
        """The control records' fields that the metrics read (``CONTROL_COLUMNS``), each a
        contiguous array, taken out in one pass over the records."""
        return control_columns(self.control)

    @property
    def t_us(self) -> np.ndarray:
        return self.columns["t_us"]

    def __len__(self) -> int:
        return len(self.control)


#: The fields of the control records that the metrics read as arrays (``control_columns``).
CONTROL_COLUMNS = ("t_us", "u", "att_d", "omega_cmd", "saturation")


@njit(cache=True)
def _control_columns(control: np.ndarray, t_us: np.ndarray, u: np.ndarray, att_d: np.ndarray,
                     omega_cmd: np.ndarray, saturation: np.ndarray) -> None:
    for i in range(control.shape[0]):
        r = control[i]
        t_us[i], saturation[i] = r.t_us, r.saturation
        for k in range(4):
            u[i, k], omega_cmd[i, k] = r.u[k], r.omega_cmd[k]
        for k in range(3):
            att_d[i, k] = r.att_d[k]


def control_columns(control: np.ndarray) -> dict[str, np.ndarray]:
    """``{name: np.ascontiguousarray(control[name])}`` for the ``CONTROL_COLUMNS``, the same
    values in one pass over the records instead of one per field (records ~150 bytes apart:
    each strided pass costs as much as the whole one)."""
    dt = control.dtype
    out = {name: np.empty(control.shape + dt.fields[name][0].shape, dt.fields[name][0].base)
           for name in CONTROL_COLUMNS}
    _control_columns(control, *out.values())
    return out


@njit(cache=True)
def _kinematics(state: np.ndarray, reference: np.ndarray, pos: np.ndarray, euler: np.ndarray,
                sigma: np.ndarray, ref_pos: np.ndarray) -> None:
    for i in range(state.shape[0]):
        r, q = state[i], reference[i]
        for k in range(3):
            pos[i, k], euler[i, k], ref_pos[i, k] = r.pos[k], r.euler[k], q.pos[k]
        for k in range(4):
            sigma[i, k] = r.sigma[k]


def metric_samples(state: np.ndarray, reference: np.ndarray,
                   control: np.ndarray) -> MetricSamples:
    """The metric samples of joined state, reference and control records (row by row the
    same ticks): one pass over the state and reference records, the control records kept as
    they are (no copy)."""
    if len(state) != len(reference) or len(state) != len(control):
        raise ValueError("joined records of different lengths")
    ms = MetricSamples.of(np.empty(len(state) * MS_WIDTH), control)
    _kinematics(state, reference, ms.pos, ms.euler, ms.sigma, ms.ref_pos)
    return ms


@njit(cache=True)
def fill_metric_state(kin: np.ndarray, i: int, s: np.ndarray) -> None:
    """Row ``i`` of the metric samples in ``kin`` (one row per control record beside it):
    the plant's state ``s`` as the tick of row ``i`` starts."""
    rows = kin.size // MS_WIDTH
    if i >= rows:
        return
    for k in range(3):
        kin[MS_POS[0] * rows + 3 * i + k] = s[k]
        kin[MS_EULER[0] * rows + 3 * i + k] = s[6 + k]
    for k in range(4):
        kin[MS_SIGMA[0] * rows + 4 * i + k] = s[16 + k]


@njit(cache=True)
def fill_metric_tick(kin: np.ndarray, control: np.ndarray, i: int, t_us: int,
                     ref: np.ndarray, out: np.ndarray, diag: np.ndarray,
                     servo_v: np.ndarray) -> None:
    """Row ``i`` of the metric samples: what the tick at ``t_us`` computed, its reference
    position and its control record (``fill_control``, numbered by the row)."""
    rows = control.shape[0]
    if i >= rows:
        return
    for k in range(3):
        kin[MS_REF_POS[0] * rows + 3 * i + k] = ref[k]
    fill_control(control, i, t_us, i % SEQ_MODULUS, out, diag, servo_v)


_UNFILLED = np.iinfo(np.uint64).max


class MetricSampler:
    """The metric samples of a flight of up to ``ticks`` ticks from t = 0, one row per tick
    (row k: the tick at k ms), in flight-long arrays: an attachment of the loop for the ticks
    it flies, and the arrays the compiled driver (``sitl.flight_kernel``) fills for its own."""

    def __init__(self, plant: Plant, autopilot: Autopilot, ticks: int) -> None:
        self.plant, self.autopilot = plant, autopilot
        self.kin = np.empty(ticks * MS_WIDTH)
        self.control = np.empty(ticks, RECORDS["control"])
        self.control["t_us"] = _UNFILLED  # every row's is written with the row

    def poll(self, t_us: int) -> None:
        fill_metric_state(self.kin, t_us // TICK_US, self.plant.state)

    def after_tick(self, t_us: int) -> None:
        ap = self.autopilot
        last = ap.last
        fill_metric_tick(self.kin, self.control, last.t_us // TICK_US, last.t_us, last.ref,
                         last.out, ap.controller.diag, last.servo_v)

    def samples(self, ticks: int) -> MetricSamples:
        """The samples of the first ``ticks`` ticks, each filled (a row left unfilled would
        be a bug of the drivers: RuntimeError)."""
        ms = MetricSamples.of(self.kin, self.control, ticks)
        if not np.array_equal(ms.t_us, np.arange(ticks, dtype=np.uint64) * TICK_US):
            raise RuntimeError("metric samples missing for some ticks")
        return ms


class _Record:
    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.row = np.zeros(1, dtype=RECORDS[topic])
        self.buf = self.row.view(np.uint8)
        self.mem = memoryview(self.buf)  # type: ignore[arg-type]
        self.seq = 0

    def offset(self, field: str) -> int:
        return RECORDS_OFFSETS[self.topic][field]

    def stamp(self, t_us: int) -> None:
        _HEADER.pack_into(self.mem, 0, t_us, self.seq)
        self.advance()

    def advance(self, count: int = 1) -> None:
        """``count`` more samples made."""
        self.seq = (self.seq + count) % SEQ_MODULUS

    def bytes(self) -> bytes:
        return self.buf.tobytes()


class SampleBuilder:
    """Records of one vehicle; sequence numbers count per topic from 0, every sample made
    whether built or skipped (``skip``)."""

    def __init__(self, plant: Plant, autopilot: Autopilot) -> None:
        self.plant, self.autopilot = plant, autopilot
        self._state = _Record("state")
        self._ref = _Record("reference")
        self._ctl = _Record("control")
        self._est = _Record("estimate")
        self._ekf = _Record("ekf")
        self._timing = _Record("timing")
        self._timing_tail = packer("timing", "lag_us", "overruns", "step_us", "speed",
                                   "mav_over_budget")
        self._timing_at = self._timing.offset("lag_us")
        self._event = _Record("event")
        self._event_tail = packer("event", "kind", "value", "text")
        self._event_at = self._event.offset("kind")
        self._text_len = RECORDS["event"].fields["text"][0].itemsize
        self._records = {r.topic: r for r in (self._state, self._ref, self._ctl, self._est,
                                               self._ekf, self._timing, self._event)}

    def state(self, t_us: int) -> bytes:
        """The plant's state, stamped ``t_us`` (the time it holds)."""
        rec = self._state
        fill_state(rec.row, 0, t_us, rec.seq, self.plant.state)
        rec.advance()
        return rec.bytes()

    def reference(self) -> bytes:
        """The reference of the autopilot's last step, stamped with that step's time."""
        ap, rec = self.autopilot, self._ref
        fill_reference(rec.row, 0, ap.last.t_us, rec.seq, ap.last.ref,
                       ap.morphing.sigma_setpoint, ap.morphing.target_config, ap.mode[0],
                       ap.mode[1])
        rec.advance()
        return rec.bytes()

    def control(self) -> bytes:
        ap, rec = self.autopilot, self._ctl
        fill_control(rec.row, 0, ap.last.t_us, rec.seq, ap.last.out, ap.controller.diag,
                     ap.last.servo_v)
        rec.advance()
        return rec.bytes()

    def estimate(self) -> bytes:
        ap, rec = self.autopilot, self._est
        fill_estimate(rec.row, 0, ap.last.t_us, rec.seq, ap.controller.diag)
        rec.advance()
        return rec.bytes()

    def ekf(self) -> bytes:
        """The on-board EKF's estimate and covariance diagonal after the autopilot's last step
        (only when it flies on its EKF)."""
        ap, rec = self.autopilot, self._ekf
        ekf, r = ap.ekf, rec.row[0]
        r["t_us"], r["seq"] = ap.last.t_us, rec.seq
        r["pos"], r["vel"], r["euler"] = ekf.out[POS], ekf.out[VEL], ekf.out[EULER]
        r["gyro_bias"], r["accel_bias"] = ekf.x[X_BG:X_BA], ekf.x[X_BA:X_LEN]
        r["var"] = np.diag(ekf.P)
        rec.advance()
        return rec.bytes()

    def seq(self, topic: str) -> int:
        """The sequence number of ``topic``'s next sample."""
        return self._records[topic].seq

    def skip(self, topics: tuple[str, ...] = ("state", "reference", "control", "estimate"),
             count: int = 1) -> None:
        """Count ``count`` samples of ``topics`` that this builder did not build (nobody
        listens, or the compiled driver filled them), so that sequence numbers count samples
        made, and a gap in them is a sample lost."""
        for topic in topics:
            self._records[topic].advance(count)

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
