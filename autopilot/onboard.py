"""The numeric frame of one tick around the controller, as compiled halves.

``begin`` runs the servo PIDs, re-evaluates the believed inertia and allocation at the measured
arm angles and detects ground contact; ``finish`` mixes the controller's [U1..U4] to rotor
speeds and writes the actuator commands. A compiled controller calls the two around its own
step in one compiled function (its ``tick``, see ``controllers.base``): one call from Python
per tick, since a call costs about a microsecond of argument unboxing and five of them cost
more than the arithmetic. A controller written in Python runs between ``prepare`` and
``finish`` instead.

Each compiled controller writes its tick out (three lines, see ``kernel_tick``): numba
cannot build it from the step, as a closure over the step is compiled again in every process
(it is not cached) and a step passed as an argument costs 10 to 50 us per call (measured with
numba 0.68).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.allocation import INVERSE_WORK, allocate, refresh_model
from autopilot.kernel_views import matrix
from autopilot.morphing import servo_pid

#: Land detector: on the ground when below GROUND_Z above home [m], not asked to climb (the
#: reference is below GROUND_REF [m], not rising and at most GROUND_REF above the vehicle)
#: and not moving vertically faster than GROUND_VZ [m/s]. The last: flown on an estimate that
#: has sunk below home while the vehicle is still in the air (the EKF's height is off by tens
#: of centimetres), a vehicle asked to be higher than it believes it is descends, it does not
#: stand; taken for grounded it flew level, without tilt, and drifted with the wind (dob, the
#: realistic square's landing: 7 m from 0.4 m up). With the exact state it is implied.
GROUND_Z, GROUND_REF, GROUND_VZ = 0.002, 0.05, 0.3

# The model block: arm angles it was evaluated at, CoG, J, rotor positions, M, M^-1, the
# scratch of M^-1 (allocation.inverse_into), the arms' directions at those angles.
MD_SIGMA, MD_COG, MD_J, MD_R, MD_M, MD_MINV, MD_WORK = 0, 4, 7, 16, 28, 44, 60
MD_ARMS = MD_WORK + INVERSE_WORK
MD_LEN = MD_ARMS + 8
# The output block: U, rotor speed commands, saturation flags, grounded, and the numerical
# fault of this tick (0: none, else 1 + the index of the first non-finite output).
OUT_U, OUT_OMEGA, OUT_SAT, OUT_GROUNDED, OUT_FAULT, OUT_LEN = 0, 4, 8, 9, 10, 11


@njit(cache=True, inline="always")
def begin(
    dt: float, armed: bool, x: np.ndarray, ref: np.ndarray, af: np.ndarray, servo: np.ndarray,
    model: np.ndarray, out: np.ndarray,
) -> bool:
    """Servo PIDs, model refresh and land detector; zero outputs while disarmed. Returns
    whether the vehicle stands on the ground and is not asked to leave it."""
    servo_pid(dt, x, servo)
    J = matrix(model[MD_J:MD_R], 3, 3)
    Minv = matrix(model[MD_MINV:MD_WORK], 4, 4)
    refresh_model(x[16:20], af, model[MD_SIGMA:MD_COG], model[MD_ARMS:MD_LEN],
                  model[MD_COG:MD_J], J, matrix(model[MD_R:MD_M], 4, 3),
                  matrix(model[MD_M:MD_MINV], 4, 4), Minv, model[MD_WORK:MD_ARMS])
    grounded = (x[2] < GROUND_Z and ref[2] < GROUND_REF and ref[5] <= 0.0
                and ref[2] <= x[2] + GROUND_REF and abs(x[5]) < GROUND_VZ)
    out[OUT_GROUNDED] = 1.0 if grounded else 0.0
    if not armed:
        for i in range(OUT_SAT + 1):
            out[i] = 0.0
    return grounded


@njit(cache=True)
def believed_inertia(model: np.ndarray) -> np.ndarray:
    """J at the measured arm angles (a view of the model block)."""
    return matrix(model[MD_J:MD_R], 3, 3)


@njit(cache=True)
def last_omega_r(out: np.ndarray) -> float:
    """w1 - w2 + w3 - w4 of the last commanded rotor speeds (the gyroscopic term's input)."""
    return out[OUT_OMEGA] - out[OUT_OMEGA + 1] + out[OUT_OMEGA + 2] - out[OUT_OMEGA + 3]


@njit(cache=True, inline="always")
def finish(
    armed: bool, af: np.ndarray, model: np.ndarray, out: np.ndarray, servo: np.ndarray,
    cmd: np.ndarray,
) -> float:
    """Mix U (when armed) to rotor speeds and write the actuator commands. A non-finite U or
    rotor speed never reaches the motors: the outputs are zeroed and OUT_FAULT says which;
    returns OUT_FAULT (a compiled tick returns it, so that Python tests one number)."""
    if armed:
        out[OUT_SAT] = allocate(matrix(model[MD_MINV:MD_WORK], 4, 4), out[OUT_U:OUT_OMEGA],
                                af, out[OUT_OMEGA:OUT_SAT])
        for i in range(OUT_SAT):
            if not math.isfinite(out[i]):
                out[OUT_FAULT] = i + 1.0
                for k in range(OUT_SAT + 1):
                    out[k] = 0.0
                break
    write_commands(out, servo, cmd)
    return out[OUT_FAULT]


@njit(cache=True)
def write_commands(out: np.ndarray, servo: np.ndarray, cmd: np.ndarray) -> None:
    for i in range(4):
        cmd[i] = out[OUT_OMEGA + i]
        cmd[4 + i] = servo[12 + i]


@njit(cache=True)
def prepare(
    dt: float, armed: bool, x: np.ndarray, ref: np.ndarray, af: np.ndarray, servo: np.ndarray,
    model: np.ndarray, out: np.ndarray, cmd: np.ndarray,
) -> bool:
    """``begin`` and the commands as they stand, for a controller written in Python: it fills
    U afterwards and ``finish`` mixes it. Returns ``grounded``."""
    grounded = begin(dt, armed, x, ref, af, servo, model, out)
    write_commands(out, servo, cmd)
    return grounded
