"""The ``.rrd`` of a run directory (``morphquad report DIR --rerun``): the run's streams fed, in
time order, through the same ``VehicleLog`` as the live view, into ``DIR/flight.rrd``, to open
with ``rerun DIR/flight.rrd`` and scrub in time."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from gcs_scripts.analysis.rerun_log import VehicleLog, blueprint, log_world, new_recording
from gcs_scripts.runs.rundir import Run, open_run

RRD_NAME = "flight.rrd"
#: The streams go in slices of this much simulation time, the topics interleaved in each.
_SLICE_US = 1_000_000
#: topic -> VehicleLog method; the reference before the state (the position error needs it).
_TOPICS = ("reference", "state", "control", "event")


def write_run_rrd(run_dir: str | os.PathLike | Run, out: str | os.PathLike | None = None) -> Path:
    """Write the recording of a run directory (default ``DIR/flight.rrd``); returns its path.
    ``RunDirError`` for a directory that cannot be read."""
    run = run_dir if isinstance(run_dir, Run) else open_run(run_dir, require=("state",))
    path = Path(out) if out is not None else run.path / RRD_NAME
    streams = {t: run.stream(t) for t in _TOPICS if t in run.topics and _has_stream(run, t)}
    sysid = int(run.manifest.get("sysid", 1))
    rec = new_recording()
    rec.save(str(path), default_blueprint=blueprint(follow_sysid=sysid))
    try:
        log_world(rec)
        vehicle = VehicleLog(rec, sysid)
        t_end = max((int(s["t_us"][-1]) for s in streams.values() if s.size), default=0)
        cursors = dict.fromkeys(streams, 0)
        for t_stop in range(_SLICE_US, t_end + _SLICE_US + 1, _SLICE_US):
            for topic, records in streams.items():
                stop = int(np.searchsorted(records["t_us"], t_stop, side="left"))
                getattr(vehicle, topic)(records[cursors[topic]:stop])
                cursors[topic] = stop
    finally:
        rec.flush()
        rec.disconnect()
    return path


def _has_stream(run: Run, topic: str) -> bool:
    from gcs_scripts.runs.rundir import stream_path

    return stream_path(run.path, topic).is_file()
