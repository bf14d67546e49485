"""The air the vehicle flies in: a mean wind, Dryden turbulence and discrete 1-cosine gusts,
seeded, as the velocity the plant's drag sees (``Plant.ext`` EXT_WIND, world ENU).

Turbulence (realism-and-link.md §3): the MIL-F-8785C Dryden forms as MathWorks tabulates them,

    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2

and H_w as H_v with (sigma_w, L_w), so that the one-sided PSD |H(j w)|^2 [(m/s)^2 / (rad/s)]
integrates to sigma^2. The low-altitude scale lengths and intensities at the height h [ft]:
L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2, sigma_u = sigma_v = sigma_w / (0.177 +
0.000823 h)^0.4. The field is frozen and carried past the vehicle by the mean wind (a hovering
vehicle's airspeed is the wind's), V floored at V_MIN. Each filter is discretised exactly:
x_k+1 = Phi x_k + w_k, w_k ~ N(0, Q_d), Phi and Q_d by Van Loan's method (IEEE TAC AC-23(3),
1978) for white noise of two-sided intensity pi (unit one-sided PSD).

u is along the mean wind, v across it (to its left), w up. Gusts blow along the mean wind's
direction: (A / 2)(1 - cos(2 pi tau / T)) over a gust of length T, the starts seeded with mean
interval P. The model samples at its own rate (RATE_HZ) and holds between: the Dryden corner
V / L is below 5 rad/s at the heights and winds it accepts.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy.linalg import expm

from autopilot.params import ParamSpec, ParamTable
from sitl.clock import next_on_grid
from sitl.config import WIND_RANGES, Wind

RATE_HZ = 100  #: the wind model's sample rate [Hz]
PERIOD_US = 1_000_000 // RATE_HZ
V_MIN = 1.0  #: floor of the speed that carries the frozen turbulence past the vehicle [m/s]
_FT = 0.3048  #: m per ft
#: Random streams of the seed (a child of SimConfig.seed, apart from the disturbance's).
_TURBULENCE_STREAM, _GUST_STREAM = 101, 102
_NOISE_BLOCK = 1024  #: normal draws fetched at a time


def dryden_scales(sigma_w: float, height_m: float) -> tuple[float, float, float, float]:
    """MIL-F-8785C low altitude: (sigma_u = sigma_v, sigma_w, L_u = L_v, L_w) [m/s, m] at
    ``height_m`` (taken as at least 10 ft, the bottom of the model)."""
    h = max(height_m / _FT, 10.0)
    k = 0.177 + 0.000823 * h
    return sigma_w / k**0.4, sigma_w, h / k**1.2 * _FT, h * _FT


def dryden_psd(kind: str, sigma: float, length: float, speed: float,
               omega: np.ndarray) -> np.ndarray:
    """The one-sided Dryden PSD [(m/s)^2 / (rad/s)] of component ``kind`` ("u", or "v"/"w")
    at angular frequencies ``omega``."""
    x = length * omega / speed
    if kind == "u":
        return sigma**2 * 2.0 * length / (math.pi * speed) / (1.0 + x * x)
    return sigma**2 * length / (math.pi * speed) * (1.0 + 3.0 * x * x) / (1.0 + x * x) ** 2


def _filter(kind: str, sigma: float, length: float, speed: float,
            dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretisation of H_kind: (Phi, chol(Q_d), C) with output y = C x."""
    tau = length / speed
    if kind == "u":
        a = np.array([[-1.0 / tau]])
        b = np.array([[1.0]])
        c = np.array([sigma * math.sqrt(2.0 * length / (math.pi * speed)) / tau])
    else:  # (1 + sqrt3 tau s) / (tau s + 1)^2 in controllable canonical form
        a = np.array([[0.0, 1.0], [-1.0 / tau**2, -2.0 / tau]])
        b = np.array([[0.0], [1.0]])
        gain = sigma * math.sqrt(length / (math.pi * speed)) / tau**2
        c = gain * np.array([1.0, math.sqrt(3.0) * tau])
    n = a.shape[0]
    van_loan = np.zeros((2 * n, 2 * n))
    van_loan[:n, :n], van_loan[:n, n:], van_loan[n:, n:] = -a, math.pi * (b @ b.T), a.T
    e = expm(van_loan * dt)
    phi = e[n:, n:].T
    q = phi @ e[:n, n:]
    return phi, np.linalg.cholesky(0.5 * (q + q.T)), c


class WindModel:
    """The wind at the vehicle, stepped at RATE_HZ; ``configure`` changes it live (the
    SIM_WIND_* parameters), from the next tick on."""

    def __init__(self, wind: Wind, seed: int) -> None:
        self._turb_rng = np.random.default_rng([seed, _TURBULENCE_STREAM])
        self._gust_rng = np.random.default_rng([seed, _GUST_STREAM])
        self._noise: list[list[float]] = []
        self._used = 0
        self._x = [0.0] * 5  # filter states: u (1), v (2), w (2)
        self._next_us: int | None = None  # next sample; None: sample at the next tick
        self._gust_start_s: float | None = None
        self.velocity = np.zeros(3)  #: the wind now, world ENU [m/s]
        #: the plant's ext holds a wind (so a change to still air must be written once)
        self.velocity_set = False
        self.configure(wind)

    def configure(self, wind: Wind) -> None:
        """New settings; the turbulence keeps its state where the filters allow it."""
        self.wind = wind
        rad, climb = math.radians(wind.direction), math.radians(wind.direction_z)
        # From ``direction`` (0 north, 90 east): it blows towards direction + 180.
        self._down = (-math.sin(rad), -math.cos(rad))  # u's direction; v is its left, w up
        self._along = (self._down[0] * math.cos(climb), self._down[1] * math.cos(climb),
                       math.sin(climb))  # the mean wind's and the gusts' direction
        self._mean = tuple(wind.speed * c for c in self._along)
        self.active = wind.speed > 0.0 or wind.turbulence > 0.0 or wind.gust > 0.0
        if wind.turbulence > 0.0:
            sigma_uv, sigma_w, l_uv, l_w = dryden_scales(wind.turbulence, wind.turbulence_height)
            speed = max(wind.speed, V_MIN)
            dt = 1.0 / RATE_HZ
            u, v, w = (_filter("u", sigma_uv, l_uv, speed, dt),
                       _filter("v", sigma_uv, l_uv, speed, dt),
                       _filter("w", sigma_w, l_w, speed, dt))
            # scalars: Phi row-major, the lower triangle of chol(Q_d) row-major, C
            self._coef = ((float(u[0][0, 0]), float(u[1][0, 0]), float(u[2][0])),
                          *((f[0].ravel().tolist(), [f[1][0, 0], f[1][1, 0], f[1][1, 1]],
                             f[2].tolist()) for f in (v, w)))
        else:
            self._x = [0.0] * 5
        if wind.gust <= 0.0:
            self._gust_start_s = None
        self._next_us = None

    def update(self, t_us: int, out: np.ndarray) -> None:
        """out[0:3] = the wind over the tick from ``t_us`` (sampled when due, else held)."""
        if self._next_us is not None and t_us < self._next_us:
            return
        self._next_us = next_on_grid(t_us, PERIOD_US)
        east, north, up = self._mean
        if self.wind.turbulence > 0.0:
            u, v, w = self._turbulence()
            dx, dy = self._down
            east, north, up = east + u * dx - v * dy, north + u * dy + v * dx, up + w
        if self.wind.gust > 0.0:
            g = self._gust(t_us * 1e-6)
            ax, ay, az = self._along
            east, north, up = east + g * ax, north + g * ay, up + g * az
        vel = self.velocity
        vel[0], vel[1], vel[2] = east, north, up
        out[0], out[1], out[2] = east, north, up
        self.velocity_set = self.active

    def _turbulence(self) -> tuple[float, float, float]:
        """One Dryden step: (u, v, w) along the wind, across it, up (in scalars: numpy's
        small-matrix products cost ~10x more at these sizes)."""
        if self._used == len(self._noise):
            self._noise = self._turb_rng.standard_normal((_NOISE_BLOCK, 5)).tolist()
            self._used = 0
        n0, n1, n2, n3, n4 = self._noise[self._used]
        self._used += 1
        x = self._x
        (pu, lu, cu), (pv, lv, cv), (pw, lw, cw) = self._coef
        x[0] = pu * x[0] + lu * n0
        x[1], x[2] = (pv[0] * x[1] + pv[1] * x[2] + lv[0] * n1,
                      pv[2] * x[1] + pv[3] * x[2] + lv[1] * n1 + lv[2] * n2)
        x[3], x[4] = (pw[0] * x[3] + pw[1] * x[4] + lw[0] * n3,
                      pw[2] * x[3] + pw[3] * x[4] + lw[1] * n3 + lw[2] * n4)
        return cu * x[0], cv[0] * x[1] + cv[1] * x[2], cw[0] * x[3] + cw[1] * x[4]

    def _gust(self, t_s: float) -> float:
        """The 1-cosine gust's speed at ``t_s``; the next one starts a seeded exponential
        interval after the last one ended."""
        w = self.wind
        if self._gust_start_s is None:
            self._gust_start_s = t_s + self._gust_rng.exponential(w.gust_interval)
        tau = t_s - self._gust_start_s
        if tau >= w.gust_duration:
            self._gust_start_s = (self._gust_start_s + w.gust_duration
                                  + self._gust_rng.exponential(w.gust_interval))
            tau = t_s - self._gust_start_s
        if tau < 0.0:
            return 0.0
        return 0.5 * w.gust * (1.0 - math.cos(2.0 * math.pi * tau / w.gust_duration))


#: The wind's live parameters (ArduPilot SITL's names where it has one) and their fields.
WIND_PARAMS = (
    ("SIM_WIND_SPD", "speed", "mean wind speed"),
    ("SIM_WIND_DIR", "direction", "direction the wind comes from (0 north, 90 east)"),
    ("SIM_WIND_DIR_Z", "direction_z", "vertical direction of the wind (90: pure updraft)"),
    ("SIM_WIND_TURB", "turbulence", "Dryden turbulence, vertical intensity sigma_w"),
    ("SIM_WIND_TURB_H", "turbulence_height", "height of the turbulence's scale lengths"),
    ("SIM_WIND_GUST", "gust", "peak of the 1-cosine gusts along the wind"),
    ("SIM_WIND_GUST_T", "gust_duration", "length of one gust"),
    ("SIM_WIND_GUST_P", "gust_interval", "mean time between gusts"),
)


def wind_param_specs(wind: Wind) -> list[ParamSpec]:
    """The SIM_WIND_* parameters, their defaults ``wind``'s settings, their ranges the
    wind's physical ranges."""
    return [ParamSpec(name, getattr(wind, field), WIND_RANGES[field].lo,
                      WIND_RANGES[field].hi, WIND_RANGES[field].unit, doc)
            for name, field, doc in WIND_PARAMS]


def wind_params(model: WindModel) -> ParamTable:
    """The SIM_WIND_* parameters of ``model``, starting at its settings (the --params file's
    [wind]); an accepted change reconfigures it from the next tick, a refused one leaves it."""
    fields = {name: field for name, field, _ in WIND_PARAMS}
    table = ParamTable(wind_param_specs(model.wind))

    def changed(name: str, value: float) -> None:
        model.configure(replace(model.wind, **{fields[name]: value}))

    table.subscribe(changed)
    return table
