"""The on-board autopilot: one ``step`` per millisecond from sensors to actuator commands.

Per tick: the guidance gives the reference; the morphing manager moves the arm set points;
then one compiled call, the controller's ``tick``, runs the servo PIDs, re-evaluates the
believed inertia and allocation at the measured arm angles, detects ground contact, runs the
controller and the mixer (``autopilot.onboard``). A controller written in Python (no ``tick``)
is called between the two halves of that call instead.
"""

from __future__ import annotations

import numpy as np

from autopilot.airframe import Airframe
from autopilot.controllers import Controller, controller_names, controller_specs, make_controller
from autopilot.estimation import EKF_SPECS, Ekf
from autopilot.events import CRITICAL, INFO, Event, EventHub
from autopilot.guidance import Guidance, HoldHere
from autopilot.io import CMD_LEN, CMD_OMEGA, SensorInput
from autopilot.morphing import FoldState, MorphingManager
from autopilot.onboard import (
    MD_COG,
    MD_J,
    MD_LEN,
    MD_R,
    MD_SIGMA,
    OUT_FAULT,
    OUT_GROUNDED,
    OUT_LEN,
    OUT_OMEGA,
    OUT_SAT,
    OUT_U,
    finish,
    prepare,
)
from autopilot.params import MORPHING_SPECS, ParamSpec, ParamTable
from autopilot.reference import REF_LEN
from autopilot.wire import CONFIG_BY_NAME, EVENT_ARMING, EVENT_NUMERICAL, NUMERICAL_CONTROLLER

#: What fills the state the controllers fly on: the exact-state reading (the paper world) or
#: the EKF on the realistic world's sensors.
ESTIMATORS = ("exact", "ekf")


def onboard_specs() -> tuple[ParamSpec, ...]:
    """The vehicle's parameter table: CTL_TYPE and the registered controllers' parameters,
    then the morphing manager's and the servos', then the estimator's."""
    return (*controller_specs(), *MORPHING_SPECS, *EKF_SPECS)


class StepRecord:
    """What the last step computed, for telemetry and the state bus (views, not copies)."""

    def __init__(self, out: np.ndarray, servo_v: np.ndarray) -> None:
        self.t_us = -1
        self.ref = np.zeros(REF_LEN)
        self.out = out
        self.u = out[OUT_U:OUT_OMEGA]
        self.omega_cmd = out[OUT_OMEGA:OUT_SAT]
        self.servo_v = servo_v

    @property
    def saturation(self) -> int:
        """Allocation saturation flags (autopilot.allocation SAT_*)."""
        return int(self.out[OUT_SAT])

    @property
    def grounded(self) -> bool:
        """The land detector's verdict: standing on the ground, not asked to climb."""
        return bool(self.out[OUT_GROUNDED])


class Autopilot:
    def __init__(
        self,
        airframe: Airframe | None = None,
        params: ParamTable | None = None,
        controller: str | None = None,
        sigma0: np.ndarray | None = None,
        estimator: str = "exact",
    ) -> None:
        if estimator not in ESTIMATORS:
            raise ValueError(f"estimator {estimator!r} unknown (choose from "
                             f"{', '.join(ESTIMATORS)})")
        self.airframe = airframe or Airframe()
        self.params = params or ParamTable(onboard_specs())
        self._af = self.airframe.packed()
        start = np.array(CONFIG_BY_NAME["X"].sigma) if sigma0 is None else np.asarray(sigma0)
        #: The one source of the vehicle's events: arming (here), arm transitions (the
        #: morphing manager), modes and failsafes (the commander).
        self.events = EventHub()
        self.morphing = MorphingManager(self.airframe, self.params, start, self.events)
        #: What the world's sensors last measured (the world writes it after each of its steps).
        self.sensors = SensorInput()
        #: The on-board EKF (estimator "ekf"), None when flying on the exact state.
        self.ekf = Ekf(self.params, self.airframe.g) if estimator == "ekf" else None
        #: The vehicle state the autopilot flies on (autopilot.io state layout): the paper
        #: world's exact-state reading, or the EKF's output.
        self.state = self.sensors.state.values if self.ekf is None else self.ekf.out
        self.guidance: Guidance = HoldHere()
        self._armed = False
        self._by_type = controller_names()  #: CTL_TYPE -> name
        self.controller: Controller = self._make(
            self._by_type[int(self.params["CTL_TYPE"])] if controller is None else controller
        )
        self.params.subscribe(self._on_param)
        self._model = np.zeros(MD_LEN)
        self._model[MD_SIGMA:MD_COG] = np.nan  # forces the first evaluation
        self._J = self._model[MD_J:MD_R].reshape(3, 3)
        self._out = np.zeros(OUT_LEN)
        self.last = StepRecord(self._out, self.morphing.servo_v)
        self._cmd = np.zeros(CMD_LEN)
        self._t_prev_us: int | None = None
        #: PX4 (main, sub) mode the flight modes are in; reported on the state bus.
        self.mode: tuple[int, int] = (0, 0)
        self._queue: list[Event] = []  #: events since the last drain_events(), oldest first
        self.events.subscribe(self._queue.append)

    # -- commands ---------------------------------------------------------------------------

    @property
    def armed(self) -> bool:
        return self._armed

    def arm(self, t_us: int | None = None, reason: str = "") -> None:
        """Motors on (``reason`` says why, e.g. "forced"); ``t_us`` default: the last step."""
        if not self._armed:
            self.controller.reset()
            self._armed = True
            self.emit(EVENT_ARMING, 1.0, "armed" + (f" ({reason})" if reason else ""), t_us=t_us)

    def disarm(self, t_us: int | None = None, reason: str = "") -> None:
        if self._armed:
            self._armed = False
            self.emit(EVENT_ARMING, 0.0, "disarmed" + (f" ({reason})" if reason else ""),
                      t_us=t_us)

    def emit(self, kind: int, value: float, text: str, severity: int = INFO,
             t_us: int | None = None) -> None:
        """An event (wire EVENT_* kind) at ``t_us`` (default: the time of the last step)."""
        self.events.emit(Event(max(self.last.t_us, 0) if t_us is None else t_us, kind, value,
                               text, severity))

    def drain_events(self) -> list[Event]:
        events = self._queue[:]
        self._queue.clear()
        return events

    @property
    def controller_name(self) -> str:
        return self.controller.name

    def select_controller(self, name: str) -> None:
        """Switch controllers (between flights or live); ValueError listing the valid names."""
        if name == self.controller.name:
            return
        self.controller = self._make(name)
        if name in self._by_type:  # a controller registered after this table was made has none
            self.params.set("CTL_TYPE", self._by_type.index(name))

    def reset_controller(self) -> None:
        """Forget integrals and filters, e.g. while standing on the ground."""
        self.controller.reset()

    def _make(self, name: str) -> Controller:
        return make_controller(name, self.params, self._af)

    def _on_param(self, name: str, value: float) -> None:
        if name == "CTL_TYPE" and self._by_type[int(value)] != self.controller.name:
            self.controller = self._make(self._by_type[int(value)])

    # -- the 1 kHz step ---------------------------------------------------------------------

    def step(self, t_us: int) -> np.ndarray:
        """Actuator commands (autopilot.io CMD layout) at ``t_us``, from the sensor input."""
        if self.ekf is not None:  # rotor speeds: the last commands (ESCs follow them)
            self.ekf.update(t_us, self.sensors, self._cmd[CMD_OMEGA])
        sensors = self.state
        dt = 1e-3 if self._t_prev_us is None else (t_us - self._t_prev_us) * 1e-6
        self._t_prev_us = t_us
        rec, ctl = self.last, self.controller
        rec.t_us = t_us
        self.guidance.update(t_us, sensors, rec.ref)
        morphing = self.morphing
        if morphing.state is FoldState.MOVING:
            morphing.update(t_us, sensors)
        tick = ctl.tick
        fault = 0.0
        if tick is not None:
            fault = tick(dt, self._armed, sensors, rec.ref, self._af, ctl.block, morphing.servo,
                         self._model, self._out, self._cmd)
        else:
            grounded = prepare(dt, self._armed, sensors, rec.ref, self._af, morphing.servo,
                               self._model, self._out, self._cmd)
            if self._armed:
                w = rec.omega_cmd
                ctl.compute(dt, sensors, rec.ref, self._J, float(w[0] - w[1] + w[2] - w[3]),
                            grounded, rec.u)
                fault = finish(True, self._af, self._model, self._out, morphing.servo,
                               self._cmd)
        if fault:
            self.numerical_fault(t_us)
        return self._cmd

    def compiled_tick(self) -> tuple | None:
        """For a driver that runs many steps in one compiled call (``sitl.flight_kernel``):
        the controller's compiled ``tick`` and what it is given after ``dt`` and ``armed``
        (sensors, reference, airframe, block, servo, model, output, commands), in its order,
        then the controller's diagnostics; None for a controller without a compiled tick."""
        ctl = self.controller
        if ctl.tick is None:
            return None
        return (ctl.tick, self.state, self.last.ref, self._af, ctl.block, self.morphing.servo,
                self._model, self._out, self._cmd, ctl.diag)

    def ran_steps(self, t_last_us: int) -> None:
        """A compiled driver ran the steps up to ``t_last_us`` (the time of the last)."""
        self._t_prev_us = t_last_us
        self.last.t_us = t_last_us

    @property
    def last_step_us(self) -> int | None:
        """The time of the last step (None before the first)."""
        return self._t_prev_us

    def numerical_fault(self, t_us: int) -> None:
        """The controller's output was not a number: the motors stay off (the kernel zeroed
        them), the vehicle disarms and says why, once."""
        i = int(self._out[OUT_FAULT]) - 1
        self._out[OUT_FAULT] = 0.0
        what = f"U{i + 1}" if i < OUT_OMEGA else f"rotor {i - OUT_OMEGA + 1} speed"
        self.emit(EVENT_NUMERICAL, NUMERICAL_CONTROLLER,
                  f"Numerical failure t={t_us * 1e-6:.3f} s: {self.controller.name} {what} "
                  "not finite", CRITICAL,
                  t_us=t_us)
        self.disarm(t_us, reason="numerical failure")
        self.controller.reset()
        self.controller.diag[:] = 0.0  # what it reports is no number either
