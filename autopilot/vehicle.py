"""The on-board autopilot: one ``step`` per millisecond from sensors to actuator commands.

Per tick: the guidance gives the reference; the morphing manager moves the arm set points;
then one compiled call runs the servo PIDs, re-evaluates the believed inertia and allocation at
the measured arm angles, detects ground contact, runs the controller and the mixer. A
controller written in Python (not a law of the compiled kernel) is called between the two
halves of that call instead.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from autopilot.airframe import Airframe
from autopilot.allocation import allocate, refresh_model
from autopilot.controllers import Controller, controller_names, make_controller
from autopilot.controllers.kernel import backstepping_step
from autopilot.controllers.structured import KernelController
from autopilot.io import CMD_LEN
from autopilot.morphing import MorphingManager, servo_pid
from autopilot.params import ParamTable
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

#: Land detector: on the ground when below GROUND_Z above home [m], not asked to climb (the
#: reference is below GROUND_REF [m] and not rising) and not moving vertically faster than
#: GROUND_VZ [m/s].
GROUND_Z, GROUND_REF, GROUND_VZ = 0.002, 0.05, 0.3

# The model block: arm angles it was evaluated at, CoG, J, rotor positions, M, M^-1.
MD_SIGMA, MD_COG, MD_J, MD_R, MD_M, MD_MINV, MD_LEN = 0, 4, 7, 16, 28, 44, 60
# The output block: U, rotor speed commands, saturation flags, grounded.
OUT_U, OUT_OMEGA, OUT_SAT, OUT_GROUNDED, OUT_LEN = 0, 4, 8, 9, 10
#: ``law`` of a controller that is not part of the compiled kernel.
LAW_PYTHON = -1


@njit(cache=True)
def onboard_step(
    law: int, dt: float, armed: bool, x: np.ndarray, ref: np.ndarray, af: np.ndarray,
    ctl: np.ndarray, servo: np.ndarray, model: np.ndarray, out: np.ndarray, cmd: np.ndarray,
) -> None:
    """Servo PIDs, model refresh, land detector and, for a kernel ``law``, controller and
    mixer: everything numeric of one tick in one compiled call (one call costs about a
    microsecond of argument unboxing; five of them cost more than the arithmetic)."""
    servo_pid(dt, x, servo)
    J = model[MD_J:MD_R].reshape((3, 3))
    Minv = model[MD_MINV:MD_LEN].reshape((4, 4))
    refresh_model(x[16:20], af, model[MD_SIGMA:MD_COG], model[MD_COG:MD_J], J,
                  model[MD_R:MD_M].reshape((4, 3)), model[MD_M:MD_MINV].reshape((4, 4)), Minv)
    grounded = (x[2] < GROUND_Z and ref[2] < GROUND_REF and ref[5] <= 0.0
                and abs(x[5]) < GROUND_VZ)
    out[OUT_GROUNDED] = 1.0 if grounded else 0.0
    u, w = out[OUT_U:OUT_OMEGA], out[OUT_OMEGA:OUT_SAT]
    if not armed:
        u[:] = 0.0
        w[:] = 0.0
        out[OUT_SAT] = 0.0
    elif law >= 0:
        omega_r = w[0] - w[1] + w[2] - w[3]
        backstepping_step(law, dt, x, ref, J, af, omega_r, grounded, ctl, u)
        out[OUT_SAT] = allocate(Minv, u, af, w)
    for i in range(4):
        cmd[i] = w[i]
        cmd[4 + i] = servo[12 + i]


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
        self.params = params or ParamTable()
        self._af = self.airframe.packed()
        start = np.array(CONFIG_BY_NAME["X"].sigma) if sigma0 is None else np.asarray(sigma0)
        self.morphing = MorphingManager(self.airframe, self.params, start)
        self.guidance: Guidance = HoldHere()
        self._armed = False
        # CTL_TYPE selects between the first two registered controllers (st, backstepping).
        self._by_type = controller_names()[:2]
        self.controller: Controller = self._make(
            self._by_type[int(self.params["CTL_TYPE"])] if controller is None else controller
        )
        self.params.subscribe(self._on_param)
        self._model = np.zeros(MD_LEN)
        self._model[MD_SIGMA:MD_COG] = np.nan  # forces the first evaluation
        self._J = self._model[MD_J:MD_R].reshape(3, 3)
        self._Minv = self._model[MD_MINV:MD_LEN].reshape(4, 4)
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
        if name in self._by_type:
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
        fused = isinstance(ctl, KernelController)
        onboard_step(ctl.law if fused else LAW_PYTHON, dt, self._armed, sensors, rec.ref,
                     self._af, ctl.block if fused else self._out, morphing.servo, self._model,
                     self._out, self._cmd)
        if self._armed and not fused:
            w = rec.omega_cmd
            ctl.compute(dt, sensors, rec.ref, self._J, float(w[0] - w[1] + w[2] - w[3]),
                        rec.grounded, rec.u)
            self._out[OUT_SAT] = allocate(self._Minv, rec.u, self._af, w)
            self._cmd[0:4] = w
        return self._cmd
