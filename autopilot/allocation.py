"""Control allocation: from [U1, U2, U3, U4] to rotor speeds, with saturation handling
(model-spec §4, policy 5a-5c).

Thrust and roll/pitch torques come first; when a rotor would leave [w_min^2, w_max^2] the yaw
torque is scaled down first, then roll and pitch, and only then are speeds clipped: the usual
mixer desaturation, so that a yaw demand the T configuration cannot meet never costs altitude.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from autopilot.airframe import (
    B_THRUST,
    GRAVITY,
    K_DRAG,
    OMEGA_MAX,
    OMEGA_MIN,
    Airframe,
    allocation_matrix,
    arm_direction,
    mass_properties,
    mass_properties_of,
    total_mass,
)

#: Above this condition number of the row-normalised matrix, use damped least squares.
COND_LIMIT = 1.0e3
#: Damping of the least-squares inverse (model-spec §4, 5a).
DLS_LAMBDA = 1.0e-2
#: The smallest normal float (C's DBL_MIN): getf2 scales by a pivot's reciprocal from here up.
_DBL_MIN = sys.float_info.min

#: Saturation flags returned by ``allocate`` (bit set).
SAT_YAW, SAT_ROLL_PITCH, SAT_CLIPPED, SAT_ILL_CONDITIONED = 1, 2, 4, 8


@njit(cache=True)
def cond_bound(A: np.ndarray) -> float:
    """An upper bound of the 2-norm condition number of the 4x4 ``A``: ||A||_F ||A^-1||_F,
    A^-1 from the adjugate (inf when singular). It costs a fraction of the SVD that
    ``np.linalg.cond`` runs, and is never below it (the Frobenius norm bounds the 2-norm)."""
    a00, a01, a02, a03 = A[0, 0], A[0, 1], A[0, 2], A[0, 3]
    a10, a11, a12, a13 = A[1, 0], A[1, 1], A[1, 2], A[1, 3]
    a20, a21, a22, a23 = A[2, 0], A[2, 1], A[2, 2], A[2, 3]
    a30, a31, a32, a33 = A[3, 0], A[3, 1], A[3, 2], A[3, 3]
    s0, s1, s2 = a00 * a11 - a10 * a01, a00 * a12 - a10 * a02, a00 * a13 - a10 * a03
    s3, s4, s5 = a01 * a12 - a11 * a02, a01 * a13 - a11 * a03, a02 * a13 - a12 * a03
    c5, c4, c3 = a22 * a33 - a32 * a23, a21 * a33 - a31 * a23, a21 * a32 - a31 * a22
    c2, c1, c0 = a20 * a33 - a30 * a23, a20 * a32 - a30 * a22, a20 * a31 - a30 * a21
    det = s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0
    if det == 0.0 or not math.isfinite(det):
        return math.inf
    adj = ((a11 * c5 - a12 * c4 + a13 * c3), (a01 * c5 - a02 * c4 + a03 * c3),
           (a31 * s5 - a32 * s4 + a33 * s3), (a21 * s5 - a22 * s4 + a23 * s3),
           (a10 * c5 - a12 * c2 + a13 * c1), (a00 * c5 - a02 * c2 + a03 * c1),
           (a30 * s5 - a32 * s2 + a33 * s1), (a20 * s5 - a22 * s2 + a23 * s1),
           (a10 * c4 - a11 * c2 + a13 * c0), (a00 * c4 - a01 * c2 + a03 * c0),
           (a30 * s4 - a31 * s2 + a33 * s0), (a20 * s4 - a21 * s2 + a23 * s0),
           (a10 * c3 - a11 * c1 + a12 * c0), (a00 * c3 - a01 * c1 + a02 * c0),
           (a30 * s3 - a31 * s1 + a32 * s0), (a20 * s3 - a21 * s1 + a22 * s0))
    adj2 = 0.0
    for v in adj:
        adj2 += v * v
    a2 = 0.0
    for i in range(4):
        for j in range(4):
            a2 += A[i, j] * A[i, j]
    return math.sqrt(a2) * math.sqrt(adj2) / abs(det)


@intrinsic
def _fma(typingctx, a, b, c):  # noqa: ANN001, ANN201 (a numba intrinsic)
    """a * b + c rounded once (llvm.fma.f64: exact on every CPU, in hardware where it has FMA)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        return builder.fma(*args)

    return sig, codegen


#: inverse_into's scratch, in floats: the pivots, then the inverse's column workspace.
INVERSE_WORK = 8


@njit(cache=True)
def inverse_into(M: np.ndarray, Minv: np.ndarray, work: np.ndarray) -> None:
    """Minv = M^-1 for a 4x4 M, without allocating (the arms move on most ticks of a flight),
    in a fixed order of IEEE operations, so that its bits are the same on every CPU.

    The order is that of LAPACK's getrf + getri as OpenBLAS 0.3 runs them for n = 4 with its
    SkylakeX kernels (what numba's np.linalg.inv called here before; its bits, test): getf2's
    left-looking LU with partial pivoting (dot and gemv tails fused multiply-adds, the
    pivot's reciprocal scaling the column), trti2's inverse of U (trmv's axpy fused), then
    getri's unblocked columns (gemv's 4x2 kernel fma(a0, x0, a1 x1), its 4x1 kernel unfused)
    and the column swaps. Minv holds the column-major factors while it works (``Minv[j, i]``
    is row i, column j); ``work``: INVERSE_WORK floats."""
    w = Minv
    for i in range(4):
        for j in range(4):
            if not math.isfinite(M[i, j]):
                raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")
            w[j, i] = M[i, j]
    piv = work[0:4]
    for j in range(4):  # getf2: column j of L and U
        for i in range(j):
            ip = int(piv[i])
            if ip != i:
                w[j, i], w[j, ip] = w[j, ip], w[j, i]
        for i in range(1, j):
            dot = 0.0
            for k in range(i):
                dot = _fma(w[k, i], w[j, k], dot)
            w[j, i] -= dot + 0.0
        if j > 0:
            for r in range(j, 4):
                t = 0.0
                for k in range(j):
                    t = _fma(w[k, r], w[j, k], t)
                w[j, r] = w[j, r] - t
        jp, big = j, abs(w[j, j])
        for r in range(j + 1, 4):
            if abs(w[j, r]) > big:
                jp, big = r, abs(w[j, r])
        piv[j] = jp
        p = w[j, jp]
        if p == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        if abs(p) >= _DBL_MIN:  # getf2 leaves a subnormal pivot's column unscaled, unswapped
            p = 1.0 / p
            if jp != j:
                for k in range(j + 1):
                    w[k, j], w[k, jp] = w[k, jp], w[k, j]
            for r in range(j + 1, 4):
                w[j, r] = p * w[j, r]
    for j in range(4):  # trti2: U^-1, column j from the columns before it
        ajj = 1.0 / w[j, j]
        w[j, j] = ajj
        for i in range(j):
            xi = w[j, i]
            for r in range(i):
                w[j, r] = _fma(xi, w[i, r], w[j, r])
            w[j, i] = w[j, i] * w[i, i]
        for r in range(j):
            w[j, r] = -ajj * w[j, r]
    col = work[4:8]
    for j in range(3, -1, -1):  # getri: A^-1 U = L^-1 column by column, from the last
        for i in range(j + 1, 4):
            col[i] = w[j, i]
            w[j, i] = 0.0
        k = j + 1
        if (3 - j) & 2:
            x0, x1 = col[k], col[k + 1]
            for r in range(4):
                w[j, r] = w[j, r] - _fma(w[k, r], x0, w[k + 1, r] * x1)
            k += 2
        if (3 - j) & 1:
            x0 = -col[k]
            for r in range(4):
                w[j, r] = w[j, r] + w[k, r] * x0
    for j in range(2, -1, -1):
        jp = int(piv[j])
        if jp != j:
            for r in range(4):
                w[j, r], w[jp, r] = w[jp, r], w[j, r]
    for i in range(4):  # back from column-major
        for j in range(i + 1, 4):
            w[i, j], w[j, i] = w[j, i], w[i, j]


@njit(cache=True)
def mixer_inverse(M: np.ndarray, af: np.ndarray, Minv: np.ndarray, work: np.ndarray) -> bool:
    """Fill Minv with the inverse of M, or its damped least-squares inverse when M is badly
    conditioned; returns True when the damped inverse was used. ``work``: INVERSE_WORK
    floats of scratch."""
    b, kd = af[B_THRUST], af[K_DRAG]
    # The row-normalised matrix goes into Minv, overwritten below: no allocation per call
    # (the arms move on most ticks of a flight).
    Mn = Minv
    scale = (1.0 / b, 5.0 / b, 5.0 / b, 1.0 / kd)
    for i in range(4):
        for j in range(4):
            Mn[i, j] = M[i, j] * scale[i]
    # The bound (with a margin far above its rounding) settles nearly every case without
    # the SVD; np.linalg.cond decides the rest, so the branch taken is the same.
    if cond_bound(Mn) <= COND_LIMIT * (1.0 - 1e-9) or np.linalg.cond(Mn) <= COND_LIMIT:
        inverse_into(M, Minv, work)
        return False
    W = np.diag(np.array([b * b, (0.2 * b) ** 2, (0.2 * b) ** 2, kd * kd]))
    Minv[:, :] = M.T @ np.linalg.inv(M @ M.T + DLS_LAMBDA**2 * W)
    return True


@njit(cache=True, inline="always")
def refresh_model(
    sigma: np.ndarray, af: np.ndarray, sigma_model: np.ndarray, arms: np.ndarray,
    cog: np.ndarray, J: np.ndarray, r: np.ndarray, M: np.ndarray, Minv: np.ndarray,
    work: np.ndarray,
) -> bool:
    """Re-evaluate CoG, inertia, allocation matrix and its inverse when the arm angles moved
    since ``sigma_model`` (NaN forces it); True when they were re-evaluated. ``arms``: the
    arms' directions at ``sigma_model`` (8 floats, ``arm_direction``'s), kept for the arms
    that hold still: a transition turns one or two of the four. ``work``: mixer_inverse's
    scratch."""
    moved = False
    for i in range(4):
        if not abs(sigma[i] - sigma_model[i]) <= 1e-9:  # NaN compares False
            moved = True
    if moved:
        for i in range(4):
            if not sigma[i] == sigma_model[i]:  # 0.0 == -0.0: the same direction
                arms[2 * i], arms[2 * i + 1] = arm_direction(sigma[i], i)
        mass_properties_of(((arms[0], arms[1]), (arms[2], arms[3]), (arms[4], arms[5]),
                            (arms[6], arms[7])), af, cog, J, r)
        allocation_matrix(r, af, M)
        mixer_inverse(M, af, Minv, work)
        sigma_model[:] = sigma
    return moved


@njit(cache=True)
def _max_scale(base: tuple, direction: tuple, lo: float, hi: float) -> float:
    """Largest s in [0, 1] that keeps base + s*direction inside [lo, hi] (base inside)."""
    s = 1.0
    for i in range(4):
        if direction[i] > 0.0:
            s = min(s, (hi - base[i]) / direction[i])
        elif direction[i] < 0.0:
            s = min(s, (lo - base[i]) / direction[i])
    return max(s, 0.0)


@njit(cache=True)
def _inside(w2: tuple, lo: float, hi: float) -> bool:
    for i in range(4):
        if w2[i] < lo or w2[i] > hi:
            return False
    return True


@njit(cache=True)
def _column(Minv: np.ndarray, k: int, u: float) -> tuple[float, float, float, float]:
    """Minv[:, k] * u."""
    return Minv[0, k] * u, Minv[1, k] * u, Minv[2, k] * u, Minv[3, k] * u


@njit(cache=True)
def _plus(a: tuple, b: tuple, s: float) -> tuple[float, float, float, float]:
    """a + s * b (s = 1.0 exactly: a + b, the same floats)."""
    return a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2], a[3] + s * b[3]


@njit(cache=True, inline="always")
def allocate(Minv: np.ndarray, U: np.ndarray, af: np.ndarray, omega: np.ndarray) -> int:
    """Rotor speeds ``omega`` for the demand ``U`` through the (pseudo-)inverse ``Minv``;
    returns the saturation flags."""
    lo, hi = af[OMEGA_MIN] ** 2, af[OMEGA_MAX] ** 2
    # Tuples, not arrays: nothing allocated per tick (the same products and sums).
    thrust = _column(Minv, 0, U[0])
    roll = _column(Minv, 1, U[1])
    roll_pitch = _plus(roll, _column(Minv, 2, U[2]), 1.0)
    yaw = _column(Minv, 3, U[3])
    flags = 0
    base = _plus(thrust, roll_pitch, 1.0)
    w2 = _plus(base, yaw, 1.0)
    if not _inside(w2, lo, hi):
        if _inside(base, lo, hi):
            flags |= SAT_YAW
            w2 = _plus(base, yaw, _max_scale(base, yaw, lo, hi))
        else:
            flags |= SAT_YAW | SAT_ROLL_PITCH
            if _inside(thrust, lo, hi):
                w2 = _plus(thrust, roll_pitch, _max_scale(thrust, roll_pitch, lo, hi))
            else:
                flags |= SAT_CLIPPED
                w2 = thrust
    for i in range(4):
        omega[i] = math.sqrt(min(max(w2[i], lo), hi))
    return flags


@njit(cache=True)
def hover_speeds(sigma: np.ndarray, af: np.ndarray, omega_sq: np.ndarray) -> float:
    """Squared rotor speeds that hover the vehicle at arm angles ``sigma`` (U = [mg, 0, 0, 0]);
    returns cond(M_n), the conditioning of the row-normalised allocation matrix."""
    cog, J, r, M = np.zeros(3), np.zeros((3, 3)), np.zeros((4, 3)), np.zeros((4, 4))
    mass_properties(sigma, af, cog, J, r)
    allocation_matrix(r, af, M)
    b, kd = af[B_THRUST], af[K_DRAG]
    scale = np.array([1.0 / b, 5.0 / b, 5.0 / b, 1.0 / kd])
    cond = np.linalg.cond(M * scale.reshape(4, 1))
    U = np.array([total_mass(af) * af[GRAVITY], 0.0, 0.0, 0.0])
    omega_sq[:] = np.linalg.solve(M, U)
    return cond


def hover_feasible(
    sigma: np.ndarray, airframe: Airframe, margin: float = 0.95
) -> tuple[bool, str]:
    """Whether the allocation can hover at ``sigma`` with every rotor spinning, no faster than
    ``margin`` of w_max and with a well-conditioned matrix; the reason when it cannot."""
    w2 = np.zeros(4)
    cond = hover_speeds(np.asarray(sigma, dtype=np.float64), airframe.packed(), w2)
    if cond > COND_LIMIT:
        return False, f"allocation ill-conditioned (cond {cond:.3g})"
    if np.any(w2 <= max(airframe.omega_min, 0.0) ** 2):
        return False, "a rotor would have to stop or reverse to hover"
    w_max = float(np.sqrt(w2.max()))
    if w_max > margin * airframe.omega_max:
        return False, f"hover needs {w_max:.0f} rad/s, above {margin:.0%} of omega_max"
    return True, "ok"
