"""A sensor that samples the plant at its own rate and delivers each sample after its latency,
both on the 1 ms tick of the simulation clock."""

from __future__ import annotations

from collections import deque

import numpy as np

from autopilot.io import Reading
from sitl.clock import next_on_grid


class SampledSensor:
    """Calls ``measure(t_us)`` every ``1 / rate_hz`` and writes the values into ``reading``
    ``latency_s`` later (rounded to the tick), with the time they were measured: the reading's
    ``t_us`` is the sample's time, so that a reading of a delayed sensor is older than now.
    ``measure`` writes into ``out``: the reading's own array when there is no latency."""

    def __init__(self, reading: Reading, rate_hz: float, latency_s: float) -> None:
        self.reading = reading
        self.period_us = int(round(1e6 / rate_hz))
        self.latency_us = 1000 * int(round(latency_s * 1000.0))
        self.out = reading.values if self.latency_us == 0 else np.zeros_like(reading.values)
        self._next_us = 0
        self._queue: deque[tuple[int, np.ndarray]] = deque()

    def measure(self, t_us: int) -> None:
        """The sensor's values of the plant's state at ``t_us`` into ``out``."""
        raise NotImplementedError

    def sample(self, t_us: int) -> None:
        """A sample if one is due at ``t_us``, and the delivery of those whose latency is up."""
        if t_us >= self._next_us:
            self._next_us = next_on_grid(t_us, self.period_us)
            self.measure(t_us)
            if self.latency_us == 0:
                self.reading.t_us = t_us
                return
            self._queue.append((t_us, self.out.copy()))
        queue = self._queue
        while queue and queue[0][0] + self.latency_us <= t_us:
            t_sample, values = queue.popleft()
            self.reading.write(t_sample, values)
