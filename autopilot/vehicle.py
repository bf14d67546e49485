"""The on-board autopilot: one ``step`` per millisecond from sensors to actuator commands.

Per tick: the guidance gives the reference; the morphing manager moves the arm set points and
runs the servo PIDs; the controller computes [U1..U4] with the inertia believed at the
measured arm angles; the allocation turns them into rotor speeds.
"""

from __future__ import annotations

import numpy as np

from autopilot.airframe import Airframe
from autopilot.allocation import allocate, refresh_model
from autopilot.controllers import Controller, controller_names, make_controller
from autopilot.io import CMD_LEN
from autopilot.morphing import MorphingManager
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
GROUND_Z, GROUND_REF, GROUND_VZ = 0.02, 0.05, 0.3


class StepRecord:
    """What the last step computed, for telemetry and the state bus."""

    def __init__(self) -> None:
        self.t_us = -1
        self.ref = np.zeros(REF_LEN)
        self.u = np.zeros(4)
        self.omega_cmd = np.zeros(4)
        self.servo_v = np.zeros(4)
        self.saturation = 0
        self.grounded = True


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
            controller or self._by_type[int(self.params["CTL_TYPE"])]
        )
        self.params.subscribe(self._on_param)
        self.last = StepRecord()
        self._cmd = np.zeros(CMD_LEN)
        self._sigma_model = np.full(4, np.nan)
        self._cog, self._J = np.zeros(3), np.zeros((3, 3))
        self._r, self._M, self._Minv = np.zeros((4, 3)), np.zeros((4, 4)), np.zeros((4, 4))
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
        rec, cmd = self.last, self._cmd
        rec.t_us = t_us
        ref = rec.ref
        self.guidance.reference(t_us, sensors, ref)
        rec.servo_v[:] = self.morphing.update(t_us, dt, sensors)
        if self.morphing.status != self._morph_status:
            self._morphing_event()
        refresh_model(sensors[16:20], self._af, self._sigma_model, self._cog, self._J, self._r,
                      self._M, self._Minv)
        rec.grounded = bool(
            sensors[2] < GROUND_Z and ref[2] < GROUND_REF and ref[5] <= 0.0
            and abs(sensors[5]) < GROUND_VZ
        )
        w = rec.omega_cmd
        if self._armed:
            omega_r = float(w[0] - w[1] + w[2] - w[3])
            self.controller.compute(dt, sensors, ref, self._J, omega_r, rec.grounded, rec.u)
            rec.saturation = allocate(self._Minv, rec.u, self._af, w)
        else:
            rec.u[:] = 0.0
            w[:] = 0.0
            rec.saturation = 0
        cmd[0:4] = w
        cmd[4:8] = rec.servo_v
        return cmd
