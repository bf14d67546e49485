"""A run directory as pandas DataFrames, one per topic (docs/analysis.md).

    from gcs_scripts.analysis import open_run
    run = open_run("runs/square")
    run.state.x_m            # world ENU x of the CoG [m], indexed by simulation time t_s [s]

Every record field becomes named columns in SI units, the unit in the name's suffix (``_m``,
``_m_s``, ``_m_s2``, ``_rad``, ``_rad_s``, ``_rad_s2``, ``_N``, ``_Nm``, ``_V``, ``_s``; none:
a pure number, an id or a count). Each frame keeps the record's exact ``t_us`` and ``seq`` and
is indexed by ``t_s`` = ``t_us`` / 1e6. The streams are decoded by the run-directory reader
(``gcs_scripts.runs.rundir``) with the directory's own schema; a field this table does not
name (a newer writer's) still becomes columns, ``<field>`` or ``<field>_<i>``, unscaled.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from gcs_scripts.runs import rundir

INDEX = "t_s"

_XYZ = ("x", "y", "z")
_AXES = ("roll", "pitch", "yaw")
_CHANNELS = (*_XYZ, *_AXES)  # the six channels of the controllers, in record order


def _each(names: tuple[str, ...], fmt: str) -> tuple[str, ...]:
    return tuple(fmt.format(n) for n in names)


def _four(fmt: str) -> tuple[str, ...]:
    return tuple(fmt.format(i) for i in range(1, 5))


#: topic -> record field -> (its columns, the factor to SI). World vectors are ENU, body
#: vectors FLU, angles ZYX in the paper's frames (docs/analysis.md has the full table).
COLUMNS: dict[str, dict[str, tuple[tuple[str, ...], float]]] = {
    "state": {
        "pos": (_each(_XYZ, "{}_m"), 1.0),
        "vel": (_each(_XYZ, "v{}_m_s"), 1.0),
        "euler": (_each(_AXES, "{}_rad"), 1.0),
        "rates": (("p_rad_s", "q_rad_s", "r_rad_s"), 1.0),
        "sigma": (_four("sigma{}_rad"), 1.0),
        "omega": (_four("omega{}_rad_s"), 1.0),
    },
    "reference": {
        "pos": (_each(_XYZ, "{}_m"), 1.0),
        "vel": (_each(_XYZ, "v{}_m_s"), 1.0),
        "acc": (_each(_XYZ, "a{}_m_s2"), 1.0),
        "yaw": (("yaw_rad",), 1.0),
        "yaw_rate": (("yaw_rate_rad_s",), 1.0),
        "sigma": (_four("sigma{}_rad"), 1.0),
        "config": (("config",), 1.0),
        "mode": (("mode",), 1.0),
        "sub_mode": (("sub_mode",), 1.0),
    },
    "control": {
        "u": (("u1_N", "u2_Nm", "u3_Nm", "u4_Nm"), 1.0),
        "ux": (("ux",), 1.0),
        "uy": (("uy",), 1.0),
        "att_d": (_each(_AXES, "{}_d_rad"), 1.0),
        "omega_cmd": (_four("omega_cmd{}_rad_s"), 1.0),
        "servo_v": (_four("servo{}_V"), 1.0),
        "saturation": (("saturation",), 1.0),
    },
    "estimate": {
        "correction": (
            (*_each(_XYZ, "v2_{}_m_s2"), *_each(_AXES, "v2_{}_rad_s2")), 1.0),
        "integral": (_each(_CHANNELS, "integral_{}_s"), 1.0),
    },
    "ekf": {
        "pos": (_each(_XYZ, "{}_m"), 1.0),
        "vel": (_each(_XYZ, "v{}_m_s"), 1.0),
        "euler": (_each(_AXES, "{}_rad"), 1.0),
        "gyro_bias": (_each(_XYZ, "gyro_bias_{}_rad_s"), 1.0),
        "accel_bias": (_each(_XYZ, "accel_bias_{}_m_s2"), 1.0),
        "var": ((*_each(_XYZ, "var_{}_m2"), *_each(_XYZ, "var_v{}_m2_s2"),
                 *_each(_AXES, "var_{}_rad2"), *_each(_XYZ, "var_gyro_bias_{}_rad2_s2"),
                 *_each(_XYZ, "var_accel_bias_{}_m2_s4")), 1.0),
    },
    "timing": {
        "lag_us": (("lag_s",), 1e-6),
        "overruns": (("overruns",), 1.0),
        "step_us": (("step_s",), 1e-6),
        "speed": (("speed",), 1.0),
    },
    "event": {
        "kind": (("kind",), 1.0),
        "value": (("value",), 1.0),
        "text": (("text",), 1.0),
    },
}
#: Kept as they are in every frame: the exact time and the per-topic sequence number.
KEYS = ("t_us", "seq")


def columns_of(topic: str, field: str, count: int) -> tuple[tuple[str, ...], float]:
    """The columns of one record field and the factor that turns it into SI units."""
    known = COLUMNS.get(topic, {}).get(field)
    if known is not None and len(known[0]) == count:
        return known
    if count == 1:
        return (field,), 1.0
    return tuple(f"{field}_{i}" for i in range(count)), 1.0


def frame_of(topic: str, records: np.ndarray) -> pd.DataFrame:
    """The DataFrame of a topic's records (a structured array of its schema's dtype)."""
    data: dict[str, np.ndarray] = {}
    for field in records.dtype.names or ():
        values = records[field]
        if field in KEYS:
            data[field] = values
            continue
        if values.dtype.kind == "S":  # NUL-padded ASCII text
            data[field] = np.char.decode(np.char.rstrip(values, b"\0"), "ascii", "replace")
            continue
        count = int(np.prod(values.shape[1:], dtype=int))
        names, scale = columns_of(topic, field, count)
        values = values.reshape(len(records), count)
        for i, name in enumerate(names):
            column = values[:, i]
            data[name] = column * scale if scale != 1.0 else column
    frame = pd.DataFrame(data)
    frame.index = pd.Index(records["t_us"] * 1e-6, name=INDEX)
    return frame


class RunFrames:
    """One run directory as DataFrames: ``run.state``, ``run["control"]``, ``run.frames()``;
    ``run.manifest`` and ``run.path`` as in the directory. Frames are built on first use."""

    def __init__(self, run: rundir.Run) -> None:
        self.run = run
        self._frames: dict[str, pd.DataFrame] = {}

    def __repr__(self) -> str:
        return f"RunFrames({str(self.path)!r})"

    @property
    def path(self) -> Path:
        return self.run.path

    @property
    def manifest(self) -> dict:
        return self.run.manifest

    @property
    def topics(self) -> tuple[str, ...]:
        return self.run.topics

    def __getitem__(self, topic: str) -> pd.DataFrame:
        frame = self._frames.get(topic)
        if frame is None:
            frame = self._frames[topic] = frame_of(topic, self.run.stream(topic))
        return frame

    def __getattr__(self, topic: str) -> pd.DataFrame:
        if topic.startswith("_") or topic not in self.run.dtypes:
            raise AttributeError(topic)
        return self[topic]

    def __iter__(self) -> Iterator[str]:
        return iter(self.topics)

    def frames(self) -> dict[str, pd.DataFrame]:
        """Every topic's frame."""
        return {topic: self[topic] for topic in self.topics}


def open_run(path: str | os.PathLike) -> RunFrames:
    """The run directory ``path`` (an offline run or a capture) as DataFrames. Raises
    ``gcs_scripts.runs.rundir.RunDirError`` (naming the path) if it is not a readable one."""
    return RunFrames(rundir.open_run(path, require=()))


def open_runs(root: str | os.PathLike) -> dict[str, RunFrames]:
    """Every run directory under ``root`` (e.g. a ``morphquad sim compare`` output), by its
    path relative to ``root``; ``root`` itself if it is one."""
    root = Path(root)
    found = sorted(p.parent for p in root.rglob(rundir.MANIFEST_NAME))
    if not found:
        raise rundir.RunDirError(f"{root}: no run directory in it (no {rundir.MANIFEST_NAME})")
    return {p.relative_to(root).as_posix(): open_run(p) for p in found}
