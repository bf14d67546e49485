"""Pacing the 1 ms loop against the wall clock (DESIGN.md, the 1 kHz loop).

- Absolute deadlines: simulation time t is due at ``wall0 + (t - sim0) / speed``, so sleeping
  errors never accumulate into drift.
- Sleep, then spin: sleep until ``SPIN_S`` before the deadline (the kernel wakes late by
  ~0.1 ms with a 1 ns timer slack), then spin to it.
- Bounded catch-up: after a stall the loop runs the missed ticks back to back; if it is more
  than ``catch_up_s`` behind, it gives those ticks up, counts an overrun (and the ticks lost),
  and re-anchors the deadlines where it is.
- ``--speed max``: no waiting; the pacer only measures the real-time factor.

The lag (wall clock minus the deadline of the tick just computed, i.e. how far simulated time
is behind wall time) is kept in a ring buffer for p50 / p99 / max.
"""

from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass

import numpy as np

#: Spin this long before a deadline instead of sleeping [s]: with a 1 ns timer slack the kernel
#: wakes a sleep ~50-80 us late; 100 us of spin costs 10 % of a core (measured: 200 us gave
#: no better lag and 6 points more CPU).
SPIN_S = 100e-6
#: Give up (overrun) when further behind than this [s of wall time].
CATCH_UP_S = 0.020
#: Lag samples kept (one per tick).
LAG_SAMPLES = 1 << 17


def parse_speed(text: str) -> float | None:
    """``1``, ``N`` (> 0) or ``max`` -> factor (None: as fast as possible)."""
    if text.strip().lower() == "max":
        return None
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"speed {text!r} is not a number or 'max'") from None
    if not value > 0 or value != value or value == float("inf"):
        raise ValueError(f"speed {text!r} must be a positive number or 'max'")
    return value


def set_timer_slack_ns(ns: int = 1) -> bool:
    """Linux: make sleeps wake closer to their deadline (PR_SET_TIMERSLACK); False elsewhere."""
    try:
        libc = ctypes.CDLL(None)
        return libc.prctl(29, ns, 0, 0, 0) == 0  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        return False


@dataclass
class PacerStats:
    ticks: int = 0
    overruns: int = 0  #: times the pacer gave up catching up and re-anchored
    ticks_lost: int = 0  #: ticks of simulated time that fell behind and were not caught up
    max_lag_us: float = 0.0
    wall_s: float = 0.0
    sim_s: float = 0.0


class Pacer:
    """Keeps simulated time on the wall clock at ``speed`` (None: unpaced)."""

    def __init__(self, speed: float | None = 1.0, catch_up_s: float = CATCH_UP_S,
                 tick_us: int = 1000) -> None:
        self.speed = speed
        self.catch_up_s = catch_up_s
        self.tick_us = tick_us
        self.stats = PacerStats()
        self._lag = np.zeros(LAG_SAMPLES, dtype=np.float32)
        self._n = 0
        self._wall0 = 0.0
        self._sim0 = 0
        self._start_wall = 0.0
        self._start_sim = 0
        self._rate_wall = 0.0
        self._rate_sim = 0
        self.measured_speed = speed or 1.0  #: simulated / wall time, last quarter second
        self.last_lag_us = 0.0
        self.last_step_us = 0.0  #: wall time of the last tick's work, set by the loop [us]

    def start(self, t_us: int) -> None:
        now = time.perf_counter()
        self._wall0 = self._start_wall = self._rate_wall = now
        self._sim0 = self._start_sim = self._rate_sim = t_us

    def wait(self, t_us: int) -> None:
        """Called after the tick that brought simulated time to ``t_us``: wait for its
        deadline (or note how late it is)."""
        now = time.perf_counter()
        st = self.stats
        st.ticks += 1
        if now - self._rate_wall >= 0.25:
            self.measured_speed = (t_us - self._rate_sim) * 1e-6 / (now - self._rate_wall)
            self._rate_wall, self._rate_sim = now, t_us
        if self.speed is None:
            return
        deadline = self._wall0 + (t_us - self._sim0) * 1e-6 / self.speed
        behind = now - deadline
        if behind > self.catch_up_s:
            st.overruns += 1
            st.ticks_lost += int(behind * self.speed * 1e6 / self.tick_us)
            self._record(behind * 1e6)
            self._wall0, self._sim0 = now, t_us
            return
        if behind < 0.0:
            sleep = -behind - SPIN_S
            if sleep > 0.0:
                time.sleep(sleep)
            now = time.perf_counter()
            while now < deadline:
                now = time.perf_counter()
        # how late the next tick starts against its deadline: simulated behind wall time
        self._record((now - deadline) * 1e6)

    def _record(self, lag_us: float) -> None:
        self.last_lag_us = lag_us
        self._lag[self._n % LAG_SAMPLES] = lag_us
        self._n += 1
        if lag_us > self.stats.max_lag_us:
            self.stats.max_lag_us = lag_us

    def note(self, t_us: int, ticks: int) -> None:
        """Unpaced runs: count ``ticks`` done up to ``t_us`` and keep the speed measured."""
        self.stats.ticks += ticks
        now = time.perf_counter()
        if now - self._rate_wall >= 0.25:
            self.measured_speed = (t_us - self._rate_sim) * 1e-6 / (now - self._rate_wall)
            self._rate_wall, self._rate_sim = now, t_us

    def finish(self, t_us: int) -> PacerStats:
        st = self.stats
        st.wall_s = time.perf_counter() - self._start_wall
        st.sim_s = (t_us - self._start_sim) * 1e-6
        return st

    def lag_percentiles(self) -> tuple[float, float, float]:
        """(p50, p99, max) of the lag over the kept samples [us]."""
        n = min(self._n, LAG_SAMPLES)
        if n == 0:
            return 0.0, 0.0, 0.0
        lag = self._lag[:n]
        p50, p99 = np.percentile(lag, [50, 99])
        return float(p50), float(p99), float(lag.max())
