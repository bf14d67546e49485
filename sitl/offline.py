"""The offline run: a paper scenario flown by the 1 ms loop with no sockets and no pacing.

Same plant, same autopilot, same loop and the same records as the SITL; the scenario's
trajectory is the guidance and its fold schedule goes to the morphing manager. The records go
to a ``sink(topic, bytes)`` (the ground side writes them into a run directory).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from autopilot.events import CRITICAL
from autopilot.vehicle import Autopilot
from autopilot.wire import (
    CONFIG_BY_NAME,
    EVENT_CRASH,
    EVENT_FOLD_FAILED,
    EVENT_NUMERICAL,
    NUMERICAL_PLANT,
    RECORDS,
    TOPICS,
)
from sitl.build import scenario_vehicle
from sitl.config import SimConfig
from sitl.loop import TICK_US
from sitl.samples import (
    MetricSampler,
    MetricSamples,
    SampleBuilder,
    control_columns,
    metric_samples,
)
from sitl.scenarios import Scenario

#: Receives (topic, whole records); the data is the sink's to keep, read-only (bytes, or a
#: memoryview of records built for it alone: no copy of a compiled stretch's records).
Sink = Callable[[str, bytes | memoryview], None]
#: Records are handed to the sink in batches of this many ticks.
_BATCH_TICKS = 1000


class FoldSchedule:
    """Asks the morphing manager for each configuration of the scenario at its time."""

    def __init__(self, scenario: Scenario, autopilot: Autopilot) -> None:
        self.pending = [(round(t * 1e6), CONFIG_BY_NAME[c].id) for t, c in scenario.fold_schedule]
        self.autopilot = autopilot
        self.refused: list[str] = []

    def poll(self, t_us: int) -> None:
        while self.pending and t_us >= self.pending[0][0]:
            _, config_id = self.pending.pop(0)
            reason = self.autopilot.morphing.request(t_us, config_id, 0.0)
            if reason is not None:
                self.refused.append(reason)
                self.autopilot.emit(EVENT_FOLD_FAILED, config_id, f"refused: {reason}")

    def after_tick(self, t_us: int) -> None:
        pass


class Recorder:
    """Every record of every tick, batched into the sink."""

    def __init__(self, builder: SampleBuilder, sink: Sink) -> None:
        self.builder, self.sink = builder, sink
        self._buffers = {t: bytearray() for t in TOPICS}
        self._ticks = 0

    def poll(self, t_us: int) -> None:
        pass

    def after_tick(self, t_us: int) -> None:
        b, buf = self.builder, self._buffers
        buf["state"] += b.state(t_us)
        buf["reference"] += b.reference()
        buf["control"] += b.control()
        buf["estimate"] += b.estimate()
        self.record_events()
        self._ticks += 1
        if self._ticks % _BATCH_TICKS == 0:
            self.flush()

    def record_events(self) -> None:
        b = self.builder
        for ev in b.autopilot.drain_events():
            self._buffers["event"] += b.event(ev.t_us, ev.kind, ev.value, ev.text)

    def flush(self) -> None:
        for topic, data in self._buffers.items():
            if data:
                self.sink(topic, bytes(data))
                data.clear()

    def rows(self, topic: str, records: np.ndarray) -> None:
        """Records built elsewhere (the compiled path), after those of the ticks before; fresh
        arrays of their own, so the sink gets their memory, not a copy (a 60 s flight's
        streams are ~34 MB)."""
        self.flush()
        self.sink(topic, memoryview(records).toreadonly().cast("B"))


@dataclass
class OfflineResult:
    scenario: str
    controller: str
    ticks: int
    sim_s: float
    wall_s: float
    crashed: bool
    crash_reason: str
    refused_folds: list[str] = field(default_factory=list)
    #: "compiled" (sitl.flight_kernel), or "per-tick" and why the compiled path was not taken.
    path: str = "per-tick"
    #: The metric samples of every tick flown, if asked for (``run_offline(samples=True)``).
    samples: MetricSamples | None = None

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("inf")


def compile_kernels() -> float:
    """Compile (or load from numba's cache) every kernel a flight uses, every registered
    controller's tick among them (the SITL may switch to any in flight) and the compiled
    whole-flight driver with each, so that a flight's timing measures flying; returns the
    seconds it took (a few minutes the very first time)."""
    t0 = time.perf_counter()
    from autopilot.allocation import hover_feasible
    from autopilot.controllers import controller_names
    from sitl.scenarios import SQUARE

    vehicle = scenario_vehicle(SQUARE)
    for name in controller_names():
        vehicle.autopilot.select_controller(name)
        try:
            vehicle.loop.tick()
        except Exception as exc:  # noqa: BLE001 - a plug-in's bug must not stop the others
            logging.getLogger("morphquad.controllers").warning(
                "morphquad: controller %r fails its first step: %s: %s", name,
                type(exc).__name__, exc)
    hover_feasible(vehicle.plant.state[16:20], vehicle.autopilot.airframe)
    vehicle.samples().state(0)
    sampler = MetricSampler(vehicle.plant, vehicle.autopilot, 1)  # a flight's metric samples
    sampler.poll(0)
    sampler.after_tick(TICK_US)
    for writable in (True, False):  # the records of a flight, and of a run read from bytes
        joined = [np.zeros(1, RECORDS[t]) for t in ("state", "reference", "control")]
        if not writable:
            joined = [np.frombuffer(r.tobytes(), r.dtype) for r in joined]
        control_columns(metric_samples(*joined).control)
    from sitl.flight_kernel import CompiledFlight

    for name in controller_names():  # the compiled path: its driver with each compiled tick
        vehicle = scenario_vehicle(SQUARE, name)
        if CompiledFlight.why_not(vehicle) is None:
            CompiledFlight(vehicle).run_to(2 * TICK_US)
    return time.perf_counter() - t0


#: How run_offline flies: the compiled path whenever the flight allows it, or always per tick.
PATHS = ("auto", "per-tick")


def run_offline(
    scenario: Scenario,
    controller: str = "st",
    config: SimConfig | None = None,
    params: dict[str, float] | None = None,
    sink: Sink | None = None,
    progress: Callable[[float], None] | None = None,
    path: str = "auto",
    samples: bool = False,
) -> OfflineResult:
    """Fly ``scenario`` with ``controller``; ``params`` override on-board parameters by name
    (ValueError naming a refused one); ``progress(fraction)`` is called every simulated second.
    ``path`` "auto" flies on the compiled path (``sitl.flight_kernel``) when the controller
    and the world allow it, else per tick (the result's ``path`` says which and why).
    ``samples``: the result holds the metric samples of every tick (``sitl.samples``), what
    the report's metrics read, written as the flight goes (no stream needed for them)."""
    if path not in PATHS:
        raise ValueError(f"unknown path {path!r} (choose from {', '.join(PATHS)})")
    vehicle = scenario_vehicle(scenario, controller, config, params)
    plant, autopilot, loop = vehicle.plant, vehicle.autopilot, vehicle.loop
    schedule = FoldSchedule(scenario, autopilot)
    loop.attachments.append(schedule)
    builder = vehicle.samples()
    recorder = Recorder(builder, sink) if sink is not None else None
    if recorder is not None:
        loop.attachments.append(recorder)
        sink("state", builder.state(0))  # the initial state, so every step has its pair
    end_us = round(scenario.duration_s * 1e6)
    sampler = MetricSampler(plant, autopilot, -(-end_us // TICK_US)) if samples else None
    if sampler is not None:
        loop.attachments.append(sampler)
    flight, how = None, "per-tick: asked for"
    if path == "auto":
        from sitl.flight_kernel import CompiledFlight

        why = CompiledFlight.why_not(vehicle, (FoldSchedule, Recorder, MetricSampler))
        if why is None:
            flight, how = CompiledFlight(vehicle, recorder and builder,
                                         recorder and recorder.rows,
                                         sampler=sampler), "compiled"
        else:
            how = f"per-tick: {why}"
    t0 = time.perf_counter()
    while loop.t_us < end_us and not plant.crashed:
        t = loop.t_us
        stop = min(end_us, t - t % 1_000_000 + 1_000_000) if progress is not None else end_us
        if schedule.pending:
            stop = min(stop, schedule.pending[0][0])
        if flight is None or stop <= t:
            loop.tick()  # the per-tick path, or the tick of a fold (the schedule's poll)
        else:
            flight.run_to(stop)
        if progress is not None and loop.t_us % 1_000_000 == 0:
            progress(loop.t_us / end_us)
    if plant.crashed:
        if plant.failure:
            autopilot.emit(EVENT_NUMERICAL, NUMERICAL_PLANT, plant.failure, CRITICAL)
        else:
            autopilot.emit(EVENT_CRASH, loop.t_us * 1e-6, plant.crash_reason)
    if recorder is not None:
        recorder.record_events()
        recorder.flush()
    wall = time.perf_counter() - t0
    return OfflineResult(
        scenario=scenario.name, controller=autopilot.controller_name, ticks=loop.t_us // TICK_US,
        sim_s=loop.t_us * 1e-6, wall_s=wall, crashed=plant.crashed,
        crash_reason=plant.crash_reason, refused_folds=schedule.refused, path=how,
        samples=sampler and sampler.samples(loop.t_us // TICK_US),
    )
