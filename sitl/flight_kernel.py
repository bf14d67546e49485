"""The compiled whole-flight path: a second driver of the same kernels, many ticks per call.

``fly_ticks`` runs the offline loop's ticks (``sitl.loop``) in one compiled call: the
scenario's reference (``scenarios.reference_at``; for the SITL at --speed max, ``sitl.batched``,
the flight mode's trajectory segment), the running arm transition
(``morphing.ramp_setpoints``), the controller's compiled tick (servo PIDs, model, controller,
mixer: ``Controller.tick``), the plant's RK4 step (``plant.rk4_step``), the exact-state sensor,
and the four 1 kHz records (``samples.fill_*``) into preallocated arrays, or (and) the flight's
metric samples (``samples.MetricSampler``) into its flight-long ones. No equation is
written here: only the order of the calls, which is the per-tick path's.

It stops, leaving the tick to the per-tick path (Python), wherever something happens that
Python handles: the time given (a fold of the schedule is due, a second of progress), a
transition that settles or times out (an event), the controller's output not finite, the plant
crashing or diverging. ``CompiledFlight`` drives a ``SimVehicle`` through both, so the
events, the crash report and the records of those ticks are the per-tick path's own code.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import from_dtype, njit, types
from numba.core import cgutils
from numba.experimental.function_type import _get_wrapper_address
from numba.extending import intrinsic

from autopilot.kernel_views import unowned
from autopilot.morphing import (
    MOVE_ON,
    SV_GAINS,
    SV_LEN,
    SV_SETPOINT,
    SV_VOLTS,
    FoldState,
    ramp_setpoints,
)
from autopilot.wire import RECORDS, SEQ_MODULUS
from sitl.build import ScenarioGuidance, SimVehicle
from sitl.loop import TICK_US
from sitl.plant import STATUS_CRASHED, STATUS_DIVERGED, rk4_step
from sitl.samples import (
    MS_WIDTH,
    MetricSampler,
    SampleBuilder,
    fill_control,
    fill_estimate,
    fill_metric_state,
    fill_metric_tick,
    fill_reference,
    fill_state,
)
from sitl.scenarios import reference_at
from sitl.sensors.paper import PERIODIC_GRID_US, PaperSensors

# Why fly_ticks returned.
STOP_AT, STOP_MORPH, STOP_FAULT, STOP_PLANT = 0, 1, 2, 3
# Its clock block: the time of the plant's state, of the last step, rows recorded, states
# handed over for the periodic sensors, the plant's status.
CK_T, CK_T_PREV, CK_ROWS, CK_SNAPS, CK_STATUS, CK_LEN = 0, 1, 2, 3, 4, 5

_A = types.float64[::1]
_TICK = types.FunctionType(types.float64(types.float64, types.boolean, _A, _A, _A, _A, _A, _A,
                                         _A, _A))
_REC = {topic: from_dtype(RECORDS[topic])[::1]
        for topic in ("state", "reference", "control", "estimate")}
_TOPICS = ("state", "reference", "control", "estimate")  #: recorded, in fly_ticks' order
#: ``reference_at``'s description of a reference: kind, legs table, circle (or segment).
Guide = tuple[int, np.ndarray, np.ndarray]
_I = types.int64
_SIGNATURE = types.int64(
    _I, _I, types.int64[::1], types.boolean, types.boolean,
    _I, types.float64[:, ::1], _A,
    _A, _A, _A, _A, _A, _A, _A, _A, _A, _A,
    _A, _A, _A, types.float64[:, :, ::1], _A, _A, _I,
    types.boolean, types.int64[::1], types.int64[::1],
    _REC["state"], _REC["reference"], _REC["control"], _REC["estimate"],
    types.boolean, _A, _REC["control"],
    types.float64[:, ::1], types.int64[::1],
)


@intrinsic
def _tick_at(typingctx, address):  # noqa: ANN001, ANN201 (a numba intrinsic)
    """The compiled tick at ``address`` (``tick_address``) as a first-class function. Handed
    the function itself, fly_ticks would ask numba's Python side for its addresses at every
    call (measured: 4-8 us, about half of the call's cost, more than two ticks)."""
    if not isinstance(address, types.Integer):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        function = cgutils.create_struct_proxy(_TICK)(context, builder)
        function.c_addr = builder.inttoptr(args[0], context.get_value_type(types.voidptr))
        return function._getvalue()  # no Python object, no jit address: calls c_addr

    return _TICK(address), codegen


@njit(_SIGNATURE, cache=True)
def fly_ticks(
    tick, stop_us, clock, armed, moving,
    guide_kind, legs, circle,
    x, ref, af, block, servo, model, out, cmd, move, diag,
    s, plant_af, pp, terms, ext, ws, origin_us,
    record, seq0, ref_tail, rec_state, rec_ref, rec_ctl, rec_est,
    sample, ms_kin, ms_ctl,
    snaps, snap_t,
):  # noqa: ANN001, ANN201 (typed by the signature)
    """Ticks from clock[CK_T] until ``stop_us`` or a STOP_*; see the module's doc. ``tick``
    is the address of the controller's compiled tick (``tick_address``)."""
    tick = _tick_at(tick)
    # The caller holds every array for the call: the kernels get them uncounted.
    clock, legs, circle, x, ref, af = (unowned(clock), unowned(legs), unowned(circle),
                                       unowned(x), unowned(ref), unowned(af))
    block, servo, model, out, cmd, move = (unowned(block), unowned(servo), unowned(model),
                                           unowned(out), unowned(cmd), unowned(move))
    diag, s, plant_af, pp, terms, ext, ws = (unowned(diag), unowned(s), unowned(plant_af),
                                             unowned(pp), unowned(terms), unowned(ext),
                                             unowned(ws))
    seq0, ref_tail = unowned(seq0), unowned(ref_tail)
    snaps, snap_t = unowned(snaps), unowned(snap_t)
    rec_state, rec_ref, rec_ctl, rec_est = (unowned(rec_state), unowned(rec_ref),
                                            unowned(rec_ctl), unowned(rec_est))
    ms_kin, ms_ctl = unowned(ms_kin), unowned(ms_ctl)
    t, t_prev = clock[CK_T], clock[CK_T_PREV]
    n, k = clock[CK_ROWS], clock[CK_SNAPS]
    code = STOP_AT
    while t < stop_us:
        if sample:  # the state the tick starts from (sitl.samples.MetricSampler.poll)
            fill_metric_state(ms_kin, t // TICK_US, s)
        # The autopilot's step (autopilot.vehicle.Autopilot.step).
        reference_at(t * 1e-6, guide_kind, legs, circle, ref)
        if moving and ramp_setpoints(t, x, move, servo) != MOVE_ON:
            code = STOP_MORPH
            break
        dt = 1e-3 if t_prev < 0 else (t - t_prev) * 1e-6
        t_prev = t
        if tick(dt, armed, x, ref, af, block, servo, model, out, cmd) != 0.0:
            code = STOP_FAULT
            break
        # The plant's step (sitl.plant.Plant.step).
        status = rk4_step((t - origin_us) * 1e-6, TICK_US * 1e-6, s, cmd, plant_af, pp, terms,
                          ext, ws)
        clock[CK_STATUS] = status
        if status == STATUS_CRASHED or status == STATUS_DIVERGED:
            code = STOP_PLANT
            break
        t += TICK_US
        # The world's sensors (sitl.sensors.PaperSensors.sample) and the recorder.
        x[:] = s
        if t % PERIODIC_GRID_US == 0:
            snaps[k, :] = s
            snap_t[k] = t
            k += 1
        if record:
            fill_state(rec_state, n, t, (seq0[0] + n) % SEQ_MODULUS, s)
            fill_reference(rec_ref, n, t_prev, (seq0[1] + n) % SEQ_MODULUS, ref,
                           servo[SV_SETPOINT:SV_GAINS], ref_tail[0], ref_tail[1], ref_tail[2])
            fill_control(rec_ctl, n, t_prev, (seq0[2] + n) % SEQ_MODULUS, out, diag,
                         servo[SV_VOLTS:SV_LEN])
            fill_estimate(rec_est, n, t_prev, (seq0[3] + n) % SEQ_MODULUS, diag)
            n += 1
        if sample:  # what the tick computed (MetricSampler.after_tick)
            fill_metric_tick(ms_kin, ms_ctl, t_prev // TICK_US, t_prev, ref, out, diag,
                             servo[SV_VOLTS:SV_LEN])
    clock[CK_T], clock[CK_T_PREV], clock[CK_ROWS], clock[CK_SNAPS] = t, t_prev, n, k
    return code


_ADDRESSES: dict[Callable, int] = {}


def tick_address(tick: Callable) -> int:
    """The address of the compiled ``tick`` (a controller's dispatcher, for the signature of
    ``Controller.tick``), fly_ticks' first argument; the dispatcher is kept, so it stays."""
    address = _ADDRESSES.get(tick)
    if address is None:
        address = _ADDRESSES[tick] = _get_wrapper_address(tick, _TICK.signature)
    return address


def _fly_ticks() -> Callable[..., int]:
    """fly_ticks' compiled entry point for its one signature: the dispatcher's own choice
    of the overload types every argument at every call (~15 us for these 35); the SITL calls
    it every few ticks."""
    global _ENTRY
    if _ENTRY is None:
        _ENTRY = fly_ticks.overloads[fly_ticks.signatures[0]].entry_point
    return _ENTRY


_ENTRY: Callable[..., int] | None = None


class CompiledFlight:
    """Flies a vehicle's loop on the compiled path, handing the ticks Python must handle to
    the per-tick path (``SimLoop.tick`` and its halves). ``rows(topic, records)`` receives
    the records of each compiled stretch (numpy arrays of the wire dtypes, fresh each time
    unless ``reuse_rows``), numbered by ``builder``; without ``rows`` nothing is recorded.
    ``sampler``: the compiled ticks write their metric samples into its arrays (it rides on
    the loop for the ticks Python flies)."""

    def __init__(self, vehicle: SimVehicle, builder: SampleBuilder | None = None,
                 rows: Callable[[str, np.ndarray], None] | None = None,
                 guide: Callable[[], Guide] | None = None, reuse_rows: bool = False,
                 sampler: MetricSampler | None = None) -> None:
        self.vehicle = vehicle
        #: Where the compiled ticks write their metric samples (None: nowhere).
        self.sampler = sampler
        self.builder, self.rows = builder, rows
        if (rows is None) != (builder is None):
            raise ValueError("rows and builder go together")
        #: Whether the next stretches record (with ``rows``); a stretch not recorded still
        #: counts its samples in ``builder`` (``skip``).
        self.record = rows is not None
        #: The reference the stretches evaluate (``reference_at``'s kind, legs, circle), asked
        #: before each one; default: the scenario's that the guidance flies.
        self.guide = guide or (lambda: vehicle.autopilot.guidance.scenario.guide)
        #: Told the number of ticks of each compiled stretch as it ends (before any tick
        #: Python handles next): where a host does what its attachments do after ticks.
        self.on_stretch: Callable[[int], None] | None = None
        self._clock = np.zeros(CK_LEN, dtype=np.int64)
        self._seq0 = np.zeros(len(_TOPICS), dtype=np.int64)
        self._tail = np.zeros(3, dtype=np.int64)
        self._no_rows = tuple(np.zeros(1, RECORDS[t]) for t in _TOPICS)
        self._no_samples = (np.zeros(MS_WIDTH), self._no_rows[2])
        self._capacity = 0
        #: Whether the records of a stretch are views of buffers the next one overwrites (for a
        #: caller that copies them at once: an array of these dtypes costs ~10 us to make,
        #: as much as ten ticks, and the SITL's stretches are about ten ticks long).
        self.reuse_rows = reuse_rows
        self._recs = self._no_rows

    @staticmethod
    def why_not(vehicle: SimVehicle, known: tuple[type, ...] = (),
                guided: bool = False) -> str | None:
        """Why ``vehicle`` cannot fly on the compiled path (None: it can); ``known``: the
        types of attachment the caller takes care of around the compiled stretches;
        ``guided``: the caller gives the reference (``guide``), not a scenario."""
        ap, loop = vehicle.autopilot, vehicle.loop
        args = ap.compiled_tick()
        if args is None:
            return f"controller {ap.controller_name!r} has no compiled tick"
        if not guided and not isinstance(ap.guidance, ScenarioGuidance):
            return "the guidance is not a scenario's trajectory"
        if type(loop.sensors) is not PaperSensors:
            return "the world's sensors are not the paper world's"
        inputs = vehicle.plant.per_tick_inputs()
        if inputs:
            return f"{' and '.join(inputs)} each tick"
        others = [type(a).__name__ for a in loop.attachments if not isinstance(a, known)]
        if others:
            return f"attachments {', '.join(others)} ride on the loop"
        arrays = (*args[1:], *vehicle.plant.kernel_arrays())
        if any(a.dtype != np.float64 or not a.flags.c_contiguous for a in arrays):
            return "the controller's arrays are not contiguous float64"
        return None

    def run_to(self, stop_us: int) -> None:
        """Advance the loop to ``stop_us`` (or until the plant crashes); the fold schedule
        and any other poll must be due no earlier than ``stop_us``."""
        loop, plant = self.vehicle.loop, self.vehicle.plant
        while loop.t_us < stop_us and not plant.crashed:
            self.advance(stop_us)

    def advance(self, stop_us: int) -> int:
        """One compiled stretch towards ``stop_us`` and, where it stopped short, the tick
        Python handles; returns the ticks of the compiled stretch (0: only a per-tick tick)."""
        loop, plant, ap = self.vehicle.loop, self.vehicle.plant, self.vehicle.autopilot
        t = loop.t_us
        if ap.armed and not plant.disturbance_restarted:
            loop.tick()  # the tick that starts the disturbance clock
            return 0
        code = self._stretch(stop_us)
        ticks = (loop.t_us - t) // TICK_US
        if ticks and self.on_stretch is not None:
            self.on_stretch(ticks)
        if code == STOP_MORPH:
            loop.tick()  # the transition's end or failure: its events are Python's
        elif code == STOP_FAULT:
            ap.numerical_fault(loop.t_us)
            loop.end_tick(loop.t_us, plant.step(loop.t_us, TICK_US, ap.compiled_tick()[8]))
        elif code == STOP_PLANT:
            loop.end_tick(loop.t_us, plant.settle(loop.t_us, TICK_US,
                                                  int(self._clock[CK_STATUS])))
        assert loop.t_us > t or code != STOP_AT, "the compiled path made no progress"
        return ticks

    def _record_buffers(self, count: int) -> tuple[np.ndarray, ...]:
        """Arrays for ``count`` records of each topic (in ``_TOPICS``' order): fresh, or
        reused (``reuse_rows``)."""
        if not self.reuse_rows:
            return tuple(np.empty(count, RECORDS[t]) for t in _TOPICS)
        if len(self._recs[0]) < count:
            self._recs = tuple(np.empty(count, RECORDS[t]) for t in _TOPICS)
        return self._recs

    def _stretch(self, stop_us: int) -> int:
        """One call of fly_ticks and its results handed back: STOP_*."""
        v = self.vehicle
        loop, plant, ap, sensors = v.loop, v.plant, v.autopilot, v.loop.sensors
        tick, *args, diag = ap.compiled_tick()
        t0 = loop.t_us
        count = max((stop_us - t0) // TICK_US, 1)
        record = self.record and self.rows is not None
        recs = self._no_rows if not record else self._record_buffers(count)
        sampler = self.sampler
        samples = self._no_samples if sampler is None else (sampler.kin, sampler.control)
        if count > self._capacity:  # the periodic states of the longest stretch so far, reused
            self._capacity = count
            self._snaps = np.empty((count * TICK_US // PERIODIC_GRID_US + 1, plant.state.size))
            self._snap_t = np.empty(self._snaps.shape[0], dtype=np.int64)
        snaps, snap_t = self._snaps, self._snap_t
        # element by element: numpy converts a tuple assigned to a slice ~1 us slower, and the
        # SITL makes some hundred stretches per simulated second
        clock, tail = self._clock, self._tail
        last = ap.last_step_us
        clock[CK_T], clock[CK_T_PREV], clock[CK_STATUS] = t0, -1 if last is None else last, \
            plant.status
        clock[CK_ROWS] = clock[CK_SNAPS] = 0
        if record:
            seq0, builder = self._seq0, self.builder
            for i, topic in enumerate(_TOPICS):
                seq0[i] = builder.seq(topic)
        tail[0] = ap.morphing.target_config
        tail[1], tail[2] = ap.mode
        kind, legs, circle = self.guide()
        code = _fly_ticks()(tick_address(tick), stop_us, clock, ap.armed,
                            ap.morphing.state is FoldState.MOVING, kind, legs, circle, *args,
                            ap.morphing.move, diag, *plant.kernel_arrays(),
                            plant.disturbance_origin_us, record, self._seq0, tail,
                            *recs, sampler is not None, *samples, snaps, snap_t)
        t, t_prev, n, k, status = clock.tolist()
        if t_prev >= 0:
            ap.ran_steps(t_prev)
        if code != STOP_PLANT:
            plant.status = status
        if t > t0:
            loop.t_us = t
            ap.sensors.state.t_us = t
        if k:
            sensors.sample_periodic_many(snap_t[:k], snaps)
        if record and n:
            self.builder.skip(_TOPICS, n)
            for topic, r in zip(_TOPICS, recs, strict=True):
                self.rows(topic, r[:n])
        elif not record and self.builder is not None and t > t0:
            self.builder.skip(_TOPICS, (t - t0) // TICK_US)
        return int(code)
