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
from autopilot.io import CMD_LEN
from autopilot.morphing import MorphingManager
from autopilot.onboard import (
    MD_COG,
    MD_J,
    MD_LEN,
    MD_R,
    MD_SIGMA,
    OUT_GROUNDED,
    OUT_LEN,
    OUT_OMEGA,
    OUT_SAT,
    OUT_U,
    finish,
    prepare,
)
from autopilot.params import MORPHING_SPECS, ParamSpec, ParamTable
from autopilot.reference import REF_LEN, Guidance, HoldHere
from autopilot.wire import (
    CONFIG_BY_ID,
    CONFIG_BY_NAME,
    EVENT_ARMING,
    EVENT_FOLD_DONE,
    EVENT_FOLD_FAILED,
    EVENT_FOLD_START,
)

Event = tuple[int, int, float, str]  #: (t_us, wire.EVENT_* kind, value, text)


def onboard_specs() -> tuple[ParamSpec, ...]:
    """The vehicle's parameter table: CTL_TYPE and the registered controllers' parameters,
    then the morphing manager's and the servos'."""
    return (*controller_specs(), *MORPHING_SPECS)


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
    ) -> None:
        self.airframe = airframe or Airframe()
        self.params = params or ParamTable(onboard_specs())
        self._af = self.airframe.packed()
        start = np.array(CONFIG_BY_NAME["X"].sigma) if sigma0 is None else np.asarray(sigma0)
        self.morphing = MorphingManager(self.airframe, self.params, start)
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
        #: Events since the last drain_events(), oldest first.
        self.events: list[Event] = []
        self._morph_status = self.morphing.status

    # -- commands ---------------------------------------------------------------------------

    @property
    def armed(self) -> bool:
        return self._armed

    def arm(self) -> None:
        if not self._armed:
            self.controller.reset()
            self._armed = True
            self.emit(EVENT_ARMING, 1.0, "armed")

    def disarm(self) -> None:
        if self._armed:
            self._armed = False
            self.emit(EVENT_ARMING, 0.0, "disarmed")

    def emit(self, kind: int, value: float, text: str) -> None:
        """Record an event (mode change, fold, failsafe...) at the time of the last step."""
        self.events.append((max(self.last.t_us, 0), kind, value, text))

    def drain_events(self) -> list[Event]:
        events, self.events = self.events, []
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

    def _morphing_event(self) -> None:
        m = self.morphing
        self._morph_status = m.status
        target = CONFIG_BY_ID.get(m.target_config)
        name = target.name if target else "custom"
        if m.status == "moving":
            self.emit(EVENT_FOLD_START, m.target_config, f"fold to {name} started")
        elif m.status == "done":
            self.emit(EVENT_FOLD_DONE, m.current_config, f"fold to {name} done")
        elif m.status == "failed":
            self.emit(EVENT_FOLD_FAILED, m.target_config, f"fold to {name} failed: {m.reason}")

    # -- the 1 kHz step ---------------------------------------------------------------------

    def step(self, t_us: int, sensors: np.ndarray) -> np.ndarray:
        """Actuator commands (autopilot.io CMD layout) for the sensor vector at ``t_us``."""
        dt = 1e-3 if self._t_prev_us is None else (t_us - self._t_prev_us) * 1e-6
        self._t_prev_us = t_us
        rec, ctl = self.last, self.controller
        rec.t_us = t_us
        self.guidance.reference(t_us, sensors, rec.ref)
        morphing = self.morphing
        if morphing.status == "moving":
            morphing.update(t_us, sensors)
        if morphing.status != self._morph_status:
            self._morphing_event()
        tick = ctl.tick
        if tick is not None:
            tick(dt, self._armed, sensors, rec.ref, self._af, ctl.block, morphing.servo,
                 self._model, self._out, self._cmd)
        else:
            grounded = prepare(dt, self._armed, sensors, rec.ref, self._af, morphing.servo,
                               self._model, self._out, self._cmd)
            if self._armed:
                w = rec.omega_cmd
                ctl.compute(dt, sensors, rec.ref, self._J, float(w[0] - w[1] + w[2] - w[3]),
                            grounded, rec.u)
                finish(True, self._af, self._model, self._out, morphing.servo, self._cmd)
        return self._cmd
