"""The compiled pieces every sensor model shares: a world vector into the body frame, the
error process (white noise plus a first-order Gauss-Markov bias) drawn in blocks, and the
quantisation and range limit of a converter.

The error of one axis at sample k is ``e_k = sigma_w n_k + b_k``, the bias a Gauss-Markov
process discretised exactly at the sample period dt: ``b_{k+1} = phi b_k + sigma_b sqrt(1 -
phi^2) m_k``, ``phi = exp(-dt / tau)``, so that its stationary sigma is ``sigma_b`` whatever
dt (Gazebo's IMU plugin and PX4's GPS simulator use the same first-order form).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Samples of the error processes drawn at once: the normals and the recursion run in one
#: compiled call per block instead of one Python call per sample.
BLOCK = 1000


@njit(cache=True)
def body_from_world(roll: float, pitch: float, yaw: float, x: float, y: float,
                    z: float) -> tuple[float, float, float]:
    """R^T v: a world vector into the body frame, R = Rz(yaw) Ry(pitch) Rx(roll) (the state's
    ZYX Euler angles; world ENU, body FLU)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    ax, ay = cy * x + sy * y, -sy * x + cy * y  # Rz^T v
    cp, sp = math.cos(pitch), math.sin(pitch)
    bx, bz = cp * ax - sp * z, sp * ax + cp * z  # Ry^T
    cr, sr = math.cos(roll), math.sin(roll)
    return bx, cr * ay + sr * bz, -sr * ay + cr * bz  # Rx^T


@njit(cache=True)
def error_block(normals: np.ndarray, bias: np.ndarray, white: np.ndarray, phi: np.ndarray,
                drive: np.ndarray, out: np.ndarray) -> None:
    """``out[k, i]`` = the error of axis i at the block's sample k, from ``normals`` (shape
    (K, 2 n): white then bias draws); ``bias`` (n) is the Gauss-Markov state, carried over."""
    n = bias.shape[0]
    for k in range(out.shape[0]):
        for i in range(n):
            out[k, i] = white[i] * normals[k, i] + bias[i]
            bias[i] = phi[i] * bias[i] + drive[i] * normals[k, n + i]


@njit(cache=True)
def quantise(x: float, lsb: float, full_scale: float) -> float:
    """``x`` to the nearest step of ``lsb`` (0: none), clipped to +-``full_scale`` (0: none)."""
    if lsb > 0.0:
        x = lsb * round(x / lsb)
    if full_scale > 0.0:
        x = min(max(x, -full_scale), full_scale)
    return x


class ErrorProcess:
    """Errors of ``n`` axes sampled every ``dt`` seconds: white sigma per sample, a
    Gauss-Markov bias (stationary sigma, correlation time) and a turn-on bias, from ``rng``."""

    def __init__(self, rng: np.random.Generator, dt: float, white: np.ndarray,
                 bias_sigma: np.ndarray, bias_tau: np.ndarray,
                 turn_on: np.ndarray | None = None) -> None:
        self.rng = rng
        self.white = np.asarray(white, dtype=np.float64)
        n = self.white.shape[0]
        self.phi = np.exp(-dt / np.asarray(bias_tau, dtype=np.float64)) * np.ones(n)
        sigma_b = np.asarray(bias_sigma, dtype=np.float64) * np.ones(n)
        self.drive = sigma_b * np.sqrt(1.0 - self.phi**2)
        #: the constant of this run (turn-on) plus a draw of the stationary in-run bias
        self.turn_on = (np.zeros(n) if turn_on is None
                        else np.asarray(turn_on, dtype=np.float64) * rng.standard_normal(n))
        self.bias = sigma_b * rng.standard_normal(n)
        self.block = np.zeros((BLOCK, n))
        self._next = BLOCK

    def draw(self, samples: int) -> np.ndarray:
        """The errors of the next ``samples`` samples, shape (samples, n)."""
        out = np.empty((samples, self.white.shape[0]))
        normals = self.rng.standard_normal((samples, 2 * self.white.shape[0]))
        error_block(normals, self.bias, self.white, self.phi, self.drive, out)
        return out + self.turn_on

    def refill(self) -> None:
        """A new ``block`` of errors (a compiled user keeps its own row count: per-tick models
        cost one compiled call per sample)."""
        self.block = self.draw(BLOCK)

    def take(self) -> int:
        """The row of ``block`` that holds the next sample's error (a new block when spent)."""
        if self._next == BLOCK:
            self.refill()
            self._next = 0
        self._next += 1
        return self._next - 1
