"""The morphing frame: what the vehicle knows of its own geometry and mass (model-spec §1-§4).

Written once and used twice: the autopilot evaluates it with the parameters it believes, the
plant with its true ones, so a test can give the autopilot a wrong model on purpose.

The kernels take the airframe as a packed float64 vector (``Airframe.packed()``) indexed by the
module-level constants below: numba unboxes an array in well under a microsecond, a named tuple
of twenty floats in about three (measured), and these run every tick.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np
from numba import njit

from autopilot.ranges import Range, check_fields

# Index of each field in Airframe.packed(); the order is the dataclass's field order.
A, D, M_BODY, M_SERVO, M_ARM, M_MOTOR, H_BODY, H_MOTOR = range(8)
B_THRUST, K_DRAG, J_ROTOR = 8, 9, 10
K_DF_X, K_DF_Y, K_DF_Z, K_AF_X, K_AF_Y, K_AF_Z = 11, 12, 13, 14, 15, 16
GRAVITY, OMEGA_MIN, OMEGA_MAX = 17, 18, 19
BODY_X, BODY_Y, INERTIA_FACTOR = 20, 21, 22

#: Rotor spin about +z_b: +1 counter-clockwise (model-spec §1); diagonal rotors spin alike.
SPIN = np.array([1.0, -1.0, 1.0, -1.0])
#: Zero direction of each arm, beta_i = (i - 2) pi / 2 (model-spec §2).
ARM_ZERO = np.array([-0.5 * math.pi, 0.0, 0.5 * math.pi, math.pi])
#: Servo joints at the corners of the central square, in units of its side a.
_CORNER = np.array([[0.5, -0.5], [0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5]])


#: The physical range of every Airframe field (a small to large multirotor of this kind).
AIRFRAME_RANGES: dict[str, Range] = {
    "a": Range(0.02, 1.0, "m"),
    "d": Range(0.05, 2.0, "m"),
    "m_body": Range(0.05, 50.0, "kg"),
    "m_servo": Range(0.0, 5.0, "kg"),
    "m_arm": Range(0.0, 5.0, "kg"),
    "m_motor": Range(0.0, 5.0, "kg"),
    "h_body": Range(0.0, 1.0, "m"),
    "h_motor": Range(-0.5, 0.5, "m"),
    "b": Range(1e-8, 1e-2, "N s^2/rad^2"),
    "k_d": Range(1e-10, 1e-3, "N m s^2/rad^2"),
    "j_r": Range(0.0, 1e-2, "kg m^2"),
    "k_df_x": Range(0.0, 1.0, "N s/m"),
    "k_df_y": Range(0.0, 1.0, "N s/m"),
    "k_df_z": Range(0.0, 1.0, "N s/m"),
    "k_af_x": Range(0.0, 1e-2, "N m s^2/rad^2"),
    "k_af_y": Range(0.0, 1e-2, "N m s^2/rad^2"),
    "k_af_z": Range(0.0, 1e-2, "N m s^2/rad^2"),
    "g": Range(0.1, 30.0, "m/s^2"),
    "omega_min": Range(0.0, 5000.0, "rad/s"),
    "omega_max": Range(1.0, 5000.0, "rad/s"),
    "body_x": Range(-0.5, 0.5, "m"),
    "body_y": Range(-0.5, 0.5, "m"),
    "inertia_factor": Range(0.2, 5.0, "1"),
}


@dataclass(frozen=True)
class Airframe:
    """Geometry, mass split and aerodynamic coefficients of the foldable quadrotor (SI units).

    Defaults: Table 2 of the paper and the assumptions of model-spec §3.1 and §7; each field's
    physical range is in AIRFRAME_RANGES.
    """

    a: float = 0.075  #: side of the square central body, servo joints at its corners [m]
    d: float = 0.21  #: arm length, servo axis to rotor [m]
    m_body: float = 0.540  #: central body (battery, electronics) as a homogeneous box [kg]
    m_servo: float = 0.040  #: each servo, a point mass at its corner [kg]
    m_arm: float = 0.030  #: each arm, a thin rod of length d [kg]
    m_motor: float = 0.070  #: each motor with propeller, a point mass at the arm tip [kg]
    h_body: float = 0.04  #: height of the central box [m]
    h_motor: float = 0.0  #: height of the rotors above the body plane [m]
    b: float = 2.9842e-5  #: thrust coefficient, F = b w^2 [N s^2/rad^2]
    k_d: float = 3.2320e-7  #: yaw drag coefficient, Q = k_d w^2 [N m s^2/rad^2]
    j_r: float = 2.8385e-5  #: rotor inertia about its spin axis [kg m^2]
    k_df_x: float = 5.567e-4  #: translational drag x [N s/m]
    k_df_y: float = 5.567e-4  #: translational drag y [N s/m]
    k_df_z: float = 6.354e-4  #: translational drag z [N s/m]
    k_af_x: float = 5.567e-4  #: rotational friction about x_b [N m s^2/rad^2]
    k_af_y: float = 5.567e-4  #: rotational friction about y_b [N m s^2/rad^2]
    k_af_z: float = 6.354e-4  #: rotational friction about z_b [N m s^2/rad^2]
    g: float = 9.81  #: gravity [m/s^2]
    omega_min: float = 0.0  #: lowest rotor speed [rad/s]
    omega_max: float = 500.0  #: highest rotor speed [rad/s]
    #: Where the central body's mass (battery, payload) sits in the structural frame [m]; 0:
    #: at the centre of the servo square, as the paper. An offset moves the CoG in every
    #: configuration (the model mismatch's CoG error is made of it).
    body_x: float = 0.0
    body_y: float = 0.0
    #: True inertia about the CoG over the lumped-mass model's (wires, frame and propellers
    #: the point masses miss); 1: the model, as the paper.
    inertia_factor: float = 1.0

    def __post_init__(self) -> None:
        check_fields("airframe", self, AIRFRAME_RANGES)
        if self.omega_min >= self.omega_max:
            raise ValueError("airframe.omega_min must be below airframe.omega_max")

    @property
    def mass(self) -> float:
        """Total mass [kg]."""
        return self.m_body + 4.0 * (self.m_servo + self.m_arm + self.m_motor)

    def packed(self) -> np.ndarray:
        """The parameters as the float64 vector the kernels index with A, D, ...: the fields
        in their order (not ``asdict``, which deep-copies: ~0.5 ms, and a fold's hover checks
        ask for it dozens of times)."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=np.float64)

    def replace(self, **changes: float) -> Airframe:
        """A copy with some fields changed (validated again)."""
        return Airframe(**{**asdict(self), **changes})


@njit(cache=True)
def total_mass(af: np.ndarray) -> float:
    return af[M_BODY] + 4.0 * (af[M_SERVO] + af[M_ARM] + af[M_MOTOR])


@njit(cache=True)
def _add_point(J: np.ndarray, m: float, x: float, y: float, z: float) -> None:
    """J += m S(r) with S(r) = (r.r) I - r r^T."""
    J[0, 0] += m * (y * y + z * z)
    J[1, 1] += m * (x * x + z * z)
    J[2, 2] += m * (x * x + y * y)
    J[0, 1] -= m * x * y
    J[0, 2] -= m * x * z
    J[1, 2] -= m * y * z


@njit(cache=True)
def arm_direction(sigma_i: float, i: int) -> tuple[float, float]:
    """Arm ``i``'s unit vector in the body plane at its angle ``sigma_i``: beta_i + sigma_i
    (model-spec §2)."""
    ang = ARM_ZERO[i] + sigma_i
    return math.cos(ang), math.sin(ang)


@njit(cache=True)
def mass_properties(
    sigma: np.ndarray, af: np.ndarray, cog: np.ndarray, J: np.ndarray, r: np.ndarray
) -> None:
    """Fill the CoG ``cog`` (3, in the structural frame), the inertia tensor about the CoG ``J``
    (3x3, Huygens-Steiner, products of inertia included) and the rotor positions relative to
    the CoG ``r`` (4x3, body axes) for arm angles ``sigma`` (model-spec §2-§3)."""
    arms = (arm_direction(sigma[0], 0), arm_direction(sigma[1], 1), arm_direction(sigma[2], 2),
            arm_direction(sigma[3], 3))
    mass_properties_of(arms, af, cog, J, r)


@njit(cache=True, inline="always")
def mass_properties_of(
    arms: tuple, af: np.ndarray, cog: np.ndarray, J: np.ndarray, r: np.ndarray
) -> None:
    """``mass_properties`` of the arms' directions ``arms`` (four ``arm_direction``): for a
    caller that keeps the directions of arms that did not move."""
    a, d = af[A], af[D]
    ms, ma, mm, hm = af[M_SERVO], af[M_ARM], af[M_MOTOR], af[H_MOTOR]
    m = total_mass(af)
    for k in range(3):
        cog[k] = 0.0
        for j in range(3):
            J[k, j] = 0.0
    box = af[M_BODY] / 12.0
    J[0, 0] = box * (a * a + af[H_BODY] ** 2)
    J[1, 1] = J[0, 0]
    J[2, 2] = box * 2.0 * a * a
    bx, by = af[BODY_X], af[BODY_Y]
    if bx != 0.0 or by != 0.0:  # skipped at the centre: the paper's numbers, bit for bit
        _add_point(J, af[M_BODY], bx, by, 0.0)
        cog[0], cog[1] = af[M_BODY] * bx, af[M_BODY] * by
    for i in range(4):
        cx, cy = a * _CORNER[i, 0], a * _CORNER[i, 1]
        ux, uy = arms[i]
        px, py = cx + d * ux, cy + d * uy
        gx, gy = cx + 0.5 * d * ux, cy + 0.5 * d * uy
        r[i, 0], r[i, 1], r[i, 2] = px, py, hm
        cog[0] += ms * cx + ma * gx + mm * px
        cog[1] += ms * cy + ma * gy + mm * py
        cog[2] += mm * hm
        _add_point(J, ms, cx, cy, 0.0)
        _add_point(J, mm, px, py, hm)
        _add_point(J, ma, gx, gy, 0.0)
        # a thin rod about its own centre: (m d^2 / 12)(I - u u^T)
        rod = ma * d * d / 12.0
        J[0, 0] += rod * (1.0 - ux * ux)
        J[1, 1] += rod * (1.0 - uy * uy)
        J[2, 2] += rod
        J[0, 1] -= rod * ux * uy
    for k in range(3):
        cog[k] /= m
    _add_point(J, -m, cog[0], cog[1], cog[2])
    if af[INERTIA_FACTOR] != 1.0:
        for k in range(3):
            for j in range(k, 3):
                J[k, j] *= af[INERTIA_FACTOR]
    J[1, 0], J[2, 0], J[2, 1] = J[0, 1], J[0, 2], J[1, 2]
    for i in range(4):
        for k in range(3):
            r[i, k] -= cog[k]


@njit(cache=True)
def allocation_matrix(r: np.ndarray, af: np.ndarray, M: np.ndarray) -> None:
    """Fill M with [U1, U2, U3, U4] = M [w1^2 .. w4^2] for rotor positions ``r`` about the CoG
    (model-spec §4: U4 row = -k_d s_i, the sign consistent with the rotors' spin)."""
    b, kd = af[B_THRUST], af[K_DRAG]
    for i in range(4):
        M[0, i] = b
        M[1, i] = b * r[i, 1]
        M[2, i] = -b * r[i, 0]
        M[3, i] = -kd * SPIN[i]


@njit(cache=True)
def controls_of_speeds(sigma: np.ndarray, omega: np.ndarray, af: np.ndarray) -> np.ndarray:
    """[U1, U2, U3, U4] = M(sigma) [w1^2 .. w4^2] of every row of ``sigma`` and ``omega``
    (N x 4 each): the thrust and torques that rotor speeds make at those arm angles, e.g. the
    controls a flight's rotor commands applied after the allocation's saturation."""
    cog, J, r, M = np.zeros(3), np.zeros((3, 3)), np.zeros((4, 3)), np.zeros((4, 4))
    out = np.empty((sigma.shape[0], 4))
    for i in range(sigma.shape[0]):
        if i == 0 or not np.array_equal(sigma[i], sigma[i - 1]):
            mass_properties(sigma[i], af, cog, J, r)
            allocation_matrix(r, af, M)
        for k in range(4):
            acc = 0.0
            for j in range(4):
                acc += M[k, j] * omega[i, j] * omega[i, j]
            out[i, k] = acc
    return out


def servo_joints(airframe: Airframe) -> np.ndarray:
    """Where the four servo joints sit in the structural frame (4x2, x and y) [m]."""
    return airframe.a * _CORNER


def frame_at(sigma: np.ndarray, airframe: Airframe) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CoG, inertia about the CoG and allocation matrix for arm angles ``sigma`` (convenience
    for analysis and tests; the loop calls the kernels with preallocated arrays)."""
    af = airframe.packed()
    cog, J, r, M = np.zeros(3), np.zeros((3, 3)), np.zeros((4, 3)), np.zeros((4, 4))
    mass_properties(np.asarray(sigma, dtype=np.float64), af, cog, J, r)
    allocation_matrix(r, af, M)
    return cog, J, M
