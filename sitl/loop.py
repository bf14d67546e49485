"""The 1 ms loop of DESIGN.md, one thread, one fixed order per tick:

1. ``poll(t_us)`` of every attachment: take what arrived (MAVLink sockets, non-blocking);
   the disturbance clock restarts at the first arming (``Plant.restart_disturbances``);
2. ``autopilot.step(t)`` -> actuator commands, from its sensor input;
3. ``plant.step(dt, commands)``: fixed-step RK4, disturbances inside; a crash or a numerical
   failure of the state (the plant leaves a finite wreck) goes to ``on_crash``, once; the
   world's sensors sample the new state into the autopilot's sensor input (``sitl.sensors``);
4.-5. ``after_tick(t_us)`` of every attachment: Zenoh samples, MAVLink telemetry, recorders;
6. pacing is the caller's business (``sitl.pacing``); an offline run does not pace at all.

The offline run and the SITL process build the same loop and differ only in attachments.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from autopilot.vehicle import Autopilot
from sitl.plant import STATUS_CRASHED, Plant
from sitl.sensors import PaperSensors, RealisticSensors, world_sensors

TICK_US = 1000  #: the one step of the plant and the autopilot [us]


class Attachment(Protocol):
    """Something that rides on the loop: a MAVLink endpoint, the Zenoh bus, a recorder."""

    def poll(self, t_us: int) -> None: ...

    def after_tick(self, t_us: int) -> None: ...


class SimLoop:
    def __init__(
        self, plant: Plant, autopilot: Autopilot, attachments: list[Attachment] | None = None,
        sensors: PaperSensors | RealisticSensors | None = None,
        on_crash: Callable[[int, Plant], None] | None = None,
    ) -> None:
        self.plant = plant
        #: Told ``(t_us, plant)`` when the plant crashes (``plant.crash_reason``, and
        #: ``plant.failure`` for a numerical failure), once.
        self.on_crash = on_crash
        self._crash_told = False
        self.autopilot = autopilot
        self.attachments: list[Attachment] = list(attachments or [])
        self.sensors = sensors or world_sensors(plant, autopilot.sensors,
                                                    exact_state=autopilot.ekf is None)
        self.t_us = 0  #: simulation time of the state the plant holds
        self.sensors.sample(self.t_us)

    def tick(self) -> None:
        """Advance the world by one tick; afterwards ``t_us`` is the time of the new state."""
        t = self.t_us
        self.begin_tick(t)
        self.finish_tick(t)

    def begin_tick(self, t: int) -> None:
        """Steps 1 of the tick from ``t``: the attachments' polls, the disturbance clock."""
        for a in self.attachments:
            a.poll(t)
        if self.autopilot.armed and not self.plant.disturbance_restarted:
            self.plant.restart_disturbances(t)

    def finish_tick(self, t: int) -> None:
        """Steps 2-5 of the tick from ``t``, once ``begin_tick`` has run."""
        cmd = self.autopilot.step(t)
        self.end_tick(t, self.plant.step(t, TICK_US, cmd))

    def end_tick(self, t: int, status: int) -> None:
        """The rest of the tick from ``t`` once the plant has stepped (its ``status``): the
        crash report, the clock, the sensors, the attachments."""
        if status == STATUS_CRASHED and not self._crash_told:
            self._crash_told = True
            if self.on_crash is not None:
                self.on_crash(t + TICK_US, self.plant)
        self.t_us = t + TICK_US
        self.sensors.sample(self.t_us)
        for a in self.attachments:
            a.after_tick(self.t_us)

    def run_until(self, t_end_us: int) -> None:
        """Unpaced ticks until the simulation clock reaches ``t_end_us``."""
        while self.t_us < t_end_us:
            self.tick()
