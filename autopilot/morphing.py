"""The morphing manager: which configuration the arms are in, transitions between them, and
the servo PIDs that drive the arms (paper Table 1, eq. 77, Table 3).

A transition moves the four servo set points from where they are to the target configuration
linearly over the requested time (0: a step, as fast as the servos go, which is what the paper
feeds its PIDs). A target that the allocation cannot hover, at the end or anywhere on the way,
is refused before anything moves.
"""

from __future__ import annotations

import math
from enum import Enum

import numpy as np
from numba import njit

from autopilot.airframe import Airframe
from autopilot.allocation import hover_feasible
from autopilot.events import INFO, WARNING, Event, EventHub
from autopilot.io import SIGMA, SIGMA_RATE
from autopilot.params import ParamTable
from autopilot.wire import (
    CONFIG_BY_ID,
    CONFIG_NONE,
    CONFIGURATIONS,
    EVENT_FOLD_DONE,
    EVENT_FOLD_FAILED,
    EVENT_FOLD_START,
    SIGMA_MAX,
    SIGMA_MIN,
)

#: The arms count as in place within this angle and below this rate.
SETTLE_ANGLE, SETTLE_RATE = 0.02, 0.1
#: ... or within that angle for this long: rates differentiated from noisy potentiometers
#: (0.0035 rad through a 30 Hz filter: ~0.8 rad/s) never fall below SETTLE_RATE, while the
#: angle noise is a fifth of SETTLE_ANGLE; exact rates settle before this hold runs out.
SETTLE_HOLD_S = 0.5
#: A transition that has not settled this long after its ramp ended has failed.
SETTLE_TIMEOUT_S = 3.0
#: Points along the path at which hover feasibility is checked.
PATH_CHECKS = 16
#: Where the arm angles and rates start in the sensor vector (for the compiled kernels).
SIGMA_AT, SIGMA_RATE_AT = SIGMA.start, SIGMA_RATE.start


class FoldState(Enum):
    """Where the arms' transition is; each change of it is one event."""

    IDLE = "idle"  #: no transition since boot
    MOVING = "moving"
    DONE = "done"
    FAILED = "failed"


# The servo block: set points, PID gains [kp, ki, kd, v_max], integrals, drive voltages.
SV_SETPOINT, SV_GAINS, SV_INT, SV_VOLTS, SV_LEN = 0, 4, 8, 12, 16


@njit(cache=True)
def servo_pid(dt: float, sensors: np.ndarray, servo: np.ndarray) -> None:
    """U_s = kp e + ki int(e) - kd sigma' per arm (derivative on the measurement, so a set-point
    step gives no kick), saturated at +-v_max with clamping anti-windup; ``servo`` is the
    SV_* block, ``sensors`` in the autopilot.io layout."""
    setpoint = servo[SV_SETPOINT:SV_GAINS]
    integral = servo[SV_INT:SV_VOLTS]
    volts = servo[SV_VOLTS:SV_LEN]
    kp, ki, kd = servo[SV_GAINS], servo[SV_GAINS + 1], servo[SV_GAINS + 2]
    v_max = servo[SV_GAINS + 3]
    for i in range(4):
        e = setpoint[i] - sensors[16 + i]
        v = kp * e + ki * integral[i] - kd * sensors[20 + i]
        if v > v_max:
            v = v_max
        elif v < -v_max:
            v = -v_max
        else:
            integral[i] += e * dt
        volts[i] = v


# The running transition's block: where it started, its goal, its start time [us] and
# duration [s], how far the arms have come (0..1, 1 when settled), and since when [us] every arm
# has been within SETTLE_ANGLE of its goal (-1: not now).
MV_START, MV_GOAL, MV_T0_US, MV_DURATION, MV_PROGRESS, MV_IN_BAND_US, MV_LEN = (
    0, 4, 8, 9, 10, 11, 12)
#: What ramp_setpoints found: still moving, the arms settled at the goal, or timed out.
MOVE_ON, MOVE_SETTLED, MOVE_TIMED_OUT = 0, 1, 2


@njit(cache=True)
def ramp_setpoints(t_us: int, sensors: np.ndarray, move: np.ndarray, servo: np.ndarray) -> int:
    """Advance a running transition to ``t_us``: the servo set points along the linear ramp
    from ``move``'s start to its goal, its progress; returns MOVE_*. The same inputs give the
    same result, so a caller may look ahead and let another caller take the tick."""
    elapsed = (t_us - move[MV_T0_US]) * 1e-6
    duration = move[MV_DURATION]
    ramp = 1.0 if duration <= 0.0 else min(elapsed / duration, 1.0)
    in_band = ramp >= 1.0
    slow = True
    travel = moved = 0.0
    for i in range(4):
        start, goal = move[MV_START + i], move[MV_GOAL + i]
        servo[SV_SETPOINT + i] = start + (goal - start) * ramp
        sigma = sensors[SIGMA_AT + i]
        in_band = in_band and abs(sigma - goal) < SETTLE_ANGLE
        slow = slow and abs(sensors[SIGMA_RATE_AT + i]) < SETTLE_RATE
        travel = max(travel, abs(goal - start))
        moved = max(moved, abs(sigma - start))
    if not in_band:
        move[MV_IN_BAND_US] = -1.0
    elif move[MV_IN_BAND_US] < 0.0:
        move[MV_IN_BAND_US] = t_us
    held = in_band and (t_us - move[MV_IN_BAND_US]) * 1e-6 >= SETTLE_HOLD_S
    if in_band and (slow or held):
        move[MV_PROGRESS] = 1.0
        return MOVE_SETTLED
    move[MV_PROGRESS] = min(moved / travel, 0.99) if travel > 0 else 0.99
    return MOVE_TIMED_OUT if elapsed > duration + SETTLE_TIMEOUT_S else MOVE_ON


def config_of(sigma: np.ndarray, tol: float = SETTLE_ANGLE) -> int:
    """Id of the configuration whose arm angles are all within ``tol`` of ``sigma``, else 0."""
    for c in CONFIGURATIONS:
        if np.all(np.abs(np.asarray(c.sigma) - sigma) <= tol):
            return c.id
    return CONFIG_NONE


class MorphingManager:
    """The arms' configuration and transitions; every start, completion and failure of a
    transition is emitted on ``events`` (FOLD_START / FOLD_DONE / FOLD_FAILED)."""

    def __init__(self, airframe: Airframe, params: ParamTable, sigma0: np.ndarray,
                 events: EventHub | None = None) -> None:
        self.airframe = airframe
        self.params = params
        self.events = events if events is not None else EventHub()
        #: The servo PIDs' block (SV_*): the autopilot's compiled step runs them every tick.
        self.servo = np.zeros(SV_LEN)
        self.sigma_setpoint = self.servo[SV_SETPOINT:SV_GAINS]
        self.sigma_setpoint[:] = sigma0
        self.servo_v = self.servo[SV_VOLTS:SV_LEN]
        self._servo_gains = self.servo[SV_GAINS:SV_INT]
        self._load_gains()
        params.subscribe(lambda name, _v: self._load_gains() if name.startswith("SRV_") else None)
        #: The running transition (MV_* block): ``ramp_setpoints`` advances it every tick.
        self.move = np.zeros(MV_LEN)
        self._start = self.move[MV_START:MV_GOAL]
        self._goal = self.move[MV_GOAL:MV_T0_US]
        self._start[:] = self._goal[:] = self.sigma_setpoint
        self.move[MV_PROGRESS] = 1.0
        self.state = FoldState.IDLE
        self.target_config = config_of(self.sigma_setpoint)
        self.current_config = self.target_config
        self.reason = ""  #: why the last transition failed
        self._what = ""  #: the running transition, as its events name it

    def _load_gains(self) -> None:
        self._servo_gains[:] = [self.params[n] for n in ("SRV_KP", "SRV_KI", "SRV_KD", "SRV_V_MAX")]

    # -- requests ---------------------------------------------------------------------------

    def request(self, t_us: int, config_id: int, duration_s: float | None = None) -> str | None:
        """Start a transition to configuration ``config_id``; None when accepted, else why not."""
        if isinstance(config_id, float):
            if not math.isfinite(config_id) or config_id != int(config_id):
                return f"invalid configuration id {config_id!r}"
            config_id = int(config_id)
        if config_id not in CONFIG_BY_ID:
            valid = ", ".join(f"{c.id} {c.name}" for c in CONFIGURATIONS)
            return f"invalid configuration id {config_id} (valid: {valid})"
        return self._start_move(t_us, np.array(CONFIG_BY_ID[config_id].sigma), duration_s,
                                config_id, f"fold to {CONFIG_BY_ID[config_id].name}")

    def request_arm(self, t_us: int, arm: int, angle: float) -> str | None:
        """Move one arm (0..3) to ``angle`` [rad]; None when accepted, else why not."""
        if not isinstance(arm, int) or not 0 <= arm <= 3:
            return f"invalid arm {arm!r} (valid: 0..3)"
        if not math.isfinite(angle) or not SIGMA_MIN <= angle <= SIGMA_MAX:
            return f"arm angle {angle!r} outside [{SIGMA_MIN}, {SIGMA_MAX:.4f}] rad"
        goal = self._goal.copy() if self.state is FoldState.MOVING \
            else self.sigma_setpoint.copy()
        goal[arm] = angle
        return self._start_move(t_us, goal, None, config_of(goal, 1e-9),
                                f"arm {arm + 1} to {math.degrees(angle):.0f} deg")

    def cancel(self, t_us: int) -> bool:
        """Stop a running transition where the set points are; True if one was running."""
        if self.state is not FoldState.MOVING:
            return False
        self._goal[:] = self.sigma_setpoint
        self._fail(t_us, "cancelled")
        return True

    def _start_move(
        self, t_us: int, goal: np.ndarray, duration_s: float | None, config_id: int, what: str
    ) -> str | None:
        if self.state is FoldState.MOVING:
            return "a transition is already running"
        if duration_s is None or not math.isfinite(duration_s) or duration_s == 0.0:
            duration_s = self.params["MORPH_TIME"]
        if duration_s < 0 or duration_s > self.params.spec("MORPH_TIME").hi:
            return f"transition time {duration_s:g} s outside [0, 30] s"
        margin = self.params["MORPH_HOV_MRG"]
        for k in range(1, PATH_CHECKS + 1):
            sigma = self.sigma_setpoint + (goal - self.sigma_setpoint) * (k / PATH_CHECKS)
            ok, why = hover_feasible(sigma, self.airframe, margin)
            if not ok:
                where = "the target" if k == PATH_CHECKS else f"{k / PATH_CHECKS:.0%} of the way"
                return f"cannot hover at {where}: {why}"
        self._start[:] = self.sigma_setpoint
        self._goal[:] = goal
        self.move[MV_T0_US] = t_us
        self.move[MV_DURATION] = float(duration_s)
        self.target_config = config_id
        self.current_config = CONFIG_NONE
        self.state = FoldState.MOVING
        self.move[MV_PROGRESS] = 0.0
        self.move[MV_IN_BAND_US] = -1.0
        self.reason = ""
        self._what = what
        self.events.emit(Event(t_us, EVENT_FOLD_START, config_id, f"{what} started", INFO))
        return None

    def _fail(self, t_us: int, reason: str) -> None:
        self.state = FoldState.FAILED
        self.reason = reason
        self.events.emit(Event(t_us, EVENT_FOLD_FAILED, self.target_config,
                               f"{self._what} failed: {reason}", WARNING))

    # -- every tick -------------------------------------------------------------------------

    def update(self, t_us: int, sensors: np.ndarray) -> None:
        """Advance the set points of a running transition and its state (the servo PIDs run
        in the autopilot's compiled step: ``servo_pid``)."""
        if self.state is FoldState.MOVING:
            found = ramp_setpoints(t_us, sensors, self.move, self.servo)
            if found == MOVE_SETTLED:
                self.state = FoldState.DONE
                self.current_config = config_of(sensors[SIGMA])
                self.events.emit(Event(t_us, EVENT_FOLD_DONE, self.current_config,
                                       f"{self._what} done", INFO))
            elif found == MOVE_TIMED_OUT:
                self._fail(t_us, "the arms did not reach the target in time")

    @property
    def progress(self) -> float:
        """How far the arms have come in the last transition, 0..1 (1 when settled)."""
        return float(self.move[MV_PROGRESS])
