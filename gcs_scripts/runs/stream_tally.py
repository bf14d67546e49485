"""Accounting of one topic's samples by sequence number: how many arrived, how many are missing.

Every record starts with ``t_us`` and a per-topic ``seq`` (uint32) that the vehicle increments
by one per sample; a jump of k + 1 means k samples were lost on the way. A jump backwards is
not a loss: the vehicle restarted (its sequences begin again), or a sample arrived twice.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autopilot.wire import SEQ_MODULUS

_HALF = SEQ_MODULUS // 2
#: Gaps kept in detail (the totals are always complete).
MAX_GAPS_KEPT = 100


@dataclass
class Gap:
    """``lost`` samples missing between ``after_seq`` and the sample stamped ``t_us``."""

    after_seq: int
    lost: int
    t_us: int

    def as_dict(self) -> dict:
        return {"after_seq": self.after_seq, "lost": self.lost, "t_us": self.t_us}


@dataclass
class SequenceTally:
    """Running totals of one topic, fed with the records as they arrive, in order."""

    samples: int = 0
    lost: int = 0
    duplicates: int = 0  #: a sequence number equal to the previous one
    restarts: int = 0  #: jumps backwards (the publisher began a new sequence)
    first_seq: int | None = None
    last_seq: int | None = None
    first_t_us: int | None = None
    last_t_us: int | None = None
    gaps: list[Gap] = field(default_factory=list)

    def feed(self, seq: np.ndarray, t_us: np.ndarray) -> int:
        """Account for the next records (their ``seq`` and ``t_us`` arrays, in arrival order);
        returns the samples found missing among them."""
        n = int(seq.size)
        if n == 0:
            return 0
        s = seq.astype(np.int64)
        prev = np.empty_like(s)
        prev[1:] = s[:-1]
        prev[0] = s[0] - 1 if self.last_seq is None else self.last_seq
        step = (s - prev) % SEQ_MODULUS  # uint32 sequences wrap
        lost_here = 0
        odd = np.flatnonzero(step != 1)
        for i in odd:
            d = int(step[i])
            if d == 0:
                self.duplicates += 1
            elif d >= _HALF:
                self.restarts += 1
            else:
                lost_here += d - 1
                if len(self.gaps) < MAX_GAPS_KEPT:
                    self.gaps.append(Gap(int(prev[i]), d - 1, int(t_us[i])))
        self.lost += lost_here
        self.samples += n
        if self.first_seq is None:
            self.first_seq = int(s[0])
            self.first_t_us = int(t_us[0])
        self.last_seq = int(s[-1])
        self.last_t_us = int(t_us[-1])
        return lost_here

    def as_dict(self) -> dict:
        """For the manifest."""
        return {
            "samples": self.samples,
            "lost": self.lost,
            "duplicates": self.duplicates,
            "restarts": self.restarts,
            "first_seq": self.first_seq,
            "last_seq": self.last_seq,
            "first_t_us": self.first_t_us,
            "last_t_us": self.last_t_us,
            "gaps": [g.as_dict() for g in self.gaps],
        }
