"""Synthetic run directories with known tracking errors, written through the real RunWriter.

Stamping as in docs/run-directory.md: the reference and control of tick k carry t = k ms, the
state after tick k carries (k+1) ms. The state at time t is built from the reference at time t
plus a known offset, so the errors after the join on t_us are exactly those offsets.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from autopilot import wire
from gcs_scripts.runs.rundir import RunWriter

TICK_US = 1000


def reference_pos(t_s: np.ndarray) -> np.ndarray:
    """A smooth 3-D path (a slow circle climbing), for figures that look like something."""
    return np.stack([1.5 * np.cos(0.3 * t_s), 1.5 * np.sin(0.3 * t_s), 2.0 + 0.1 * t_s], axis=1)


def records(
    n_ticks: int,
    pos_err: tuple[float, float, float] = (0.1, 0.0, 0.0),
    att_err: tuple[float, float, float] = (0.0, 0.0, 0.0),
    u: tuple[float, float, float, float] = (10.0, 0.1, -0.2, 0.05),
    yaw_d: float = 0.0,
    configs: tuple[int, ...] = (1,),
) -> dict[str, np.ndarray]:
    """The state, reference and control records of ``n_ticks`` ticks. ``configs`` is split into
    equal stretches of ``reference.config`` (and the matching arm set points)."""
    k = np.arange(n_ticks)
    ref = np.zeros(n_ticks, wire.RECORDS["reference"])
    ctl = np.zeros(n_ticks, wire.RECORDS["control"])
    st = np.zeros(n_ticks, wire.RECORDS["state"])
    ref["t_us"] = ctl["t_us"] = k * TICK_US
    st["t_us"] = (k + 1) * TICK_US
    ref["seq"] = ctl["seq"] = st["seq"] = k
    ref["pos"] = reference_pos(ref["t_us"] * 1e-6)
    ref["yaw"] = yaw_d
    cfg = np.asarray(configs, dtype=np.uint8)[(k * len(configs)) // n_ticks]
    ref["config"] = cfg
    ref["sigma"] = np.array([wire.CONFIG_BY_ID[c].sigma for c in configs])[
        (k * len(configs)) // n_ticks]
    ctl["u"] = u
    ctl["att_d"] = (0.01 * np.sin(ref["t_us"] * 1e-6)[:, None]) * np.array([1.0, -1.0, 0.0])
    ctl["att_d"][:, 2] = yaw_d
    ctl["omega_cmd"] = 400.0
    # State at time t = reference/control at t plus the known offsets.
    t_state = st["t_us"] * 1e-6
    st["pos"] = reference_pos(t_state) + np.asarray(pos_err)
    att_d_state = np.zeros((n_ticks, 3))
    att_d_state[:, :2] = (0.01 * np.sin(t_state)[:, None]) * np.array([1.0, -1.0])
    att_d_state[:, 2] = yaw_d
    euler = att_d_state + np.asarray(att_err)
    euler[:, 2] = (euler[:, 2] + math.pi) % (2 * math.pi) - math.pi  # as an attitude reports it
    st["euler"] = euler
    st["sigma"] = ref["sigma"]
    st["omega"] = 400.0 + np.sin(t_state)[:, None]
    return {"state": st, "reference": ref, "control": ctl}


def make_run(
    path: Path, n_ticks: int = 2000, manifest: dict | None = None, per_tick: bool = False,
    **kw: object,
) -> Path:
    """Write a complete run directory; ``per_tick`` writes one record per call, as a loop does."""
    recs = records(n_ticks, **kw)
    w = RunWriter(path)
    if per_tick:
        for i in range(n_ticks):
            for topic in ("reference", "control", "state"):
                w.write(topic, recs[topic][i : i + 1])
    else:
        for topic, r in recs.items():
            w.write(topic, r)
    info = {"kind": "sim", "scenario": "square", "controller": "st", "seed": 0}
    info.update(manifest or {})
    return w.close(info)
