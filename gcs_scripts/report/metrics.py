"""The paper's eq. (84) from the 1 kHz samples of a run, with its per-axis parts.

    MSE_position = mean(ex² + ey² + ez²),   e = state.pos − reference.pos
    MSE_attitude = mean(eφ² + eθ² + eψ²),   e = state.euler − control.att_d (eψ wrapped to [−π, π])
    MSI          = mean(U1² + U2² + U3² + U4²),  U = control.u

All three are taken over the same N samples: the ticks where state, reference and control
share a ``t_us`` (``Run.join``), i.e. each reference/control beside the state it was computed
from. Every sample is used; nothing is downsampled here.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcs_scripts.runs.rundir import Run, RunDirError, write_json_atomic

METRICS_NAME = "metrics.json"
POSITION_AXES = ("x", "y", "z")
ATTITUDE_AXES = ("roll", "pitch", "yaw")
#: The keys of ``compute_metrics``, in its order (a campaign's table has a column for each).
METRIC_KEYS: tuple[str, ...] = (
    "mse_position", "mse_attitude", "msi",
    *(f"mse_{a}" for a in (*POSITION_AXES, *ATTITUDE_AXES)), *(f"msi_u{i}" for i in range(1, 5)),
    "n_samples", "t_start_s", "t_end_s", "duration_s", "max_position_error",
    "rms_position_error",
)


def wrap_pi(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [−π, π): a yaw error of 359° is an error of −1°."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class Tracking:
    """The joined samples of a run and their tracking errors, row by row."""

    t_s: np.ndarray  #: (N,) simulation time [s]
    state: np.ndarray  #: (N,) state records
    reference: np.ndarray  #: (N,) reference records
    control: np.ndarray  #: (N,) control records
    e_pos: np.ndarray  #: (N, 3) state.pos − reference.pos [m]
    e_att: np.ndarray  #: (N, 3) state.euler − control.att_d, yaw wrapped [rad]


def tracking(run: Run) -> Tracking:
    """Join state, reference and control on ``t_us`` and compute the tracking errors; only
    the samples inside the manifest's ``window_us`` [first, last] when it has one (a SITL
    flight marks the scenario's part of a longer capture so)."""
    joined = run.join(("state", "reference", "control"))
    window = run.manifest.get("window_us")
    if window is not None:
        keep = (joined["t_us"] >= int(window[0])) & (joined["t_us"] <= int(window[1]))
        joined = {k: v[keep] for k, v in joined.items()}
    for topic, name in (("state", "pos"), ("state", "euler"), ("reference", "pos"),
                        ("control", "att_d"), ("control", "u")):
        run.field(topic, name)  # a clear error if an older/newer schema lacks a field
    if joined["t_us"].size == 0:
        raise RunDirError(
            f"{run.path}: state, reference and control share no t_us"
            + (f" inside window_us {window}" if window is not None else
               " (expected state stamped k+1 ms beside reference/control stamped k ms)")
        )
    state, reference, control = joined["state"], joined["reference"], joined["control"]
    e_pos = state["pos"] - reference["pos"]
    e_att = state["euler"] - control["att_d"]
    e_att[:, 2] = wrap_pi(e_att[:, 2])
    return Tracking(joined["t_us"] / 1e6, state, reference, control, e_pos, e_att)


def compute_metrics(run: Run) -> dict[str, float | int]:
    """Eq. (84) and its parts as a plain dict of numbers (keys in the module docstring and
    docs: ``mse_position``, ``mse_attitude``, ``msi``, ``mse_x`` ... ``msi_u4``, ``n_samples``,
    ``duration_s``, ``t_start_s``, ``t_end_s``, ``max_position_error``, ``rms_position_error``)."""
    tr = tracking(run)
    u = tr.control["u"]
    mse_pos_axes = np.mean(tr.e_pos**2, axis=0)
    mse_att_axes = np.mean(tr.e_att**2, axis=0)
    msi_axes = np.mean(u**2, axis=0)
    pos_err_norm2 = np.sum(tr.e_pos**2, axis=1)
    out: dict[str, float | int] = {
        "mse_position": float(mse_pos_axes.sum()),
        "mse_attitude": float(mse_att_axes.sum()),
        "msi": float(msi_axes.sum()),
    }
    out.update({f"mse_{a}": float(v) for a, v in zip(POSITION_AXES, mse_pos_axes, strict=True)})
    out.update({f"mse_{a}": float(v) for a, v in zip(ATTITUDE_AXES, mse_att_axes, strict=True)})
    out.update({f"msi_u{i + 1}": float(v) for i, v in enumerate(msi_axes)})
    out["n_samples"] = int(tr.t_s.size)
    out["t_start_s"] = float(tr.t_s[0])
    out["t_end_s"] = float(tr.t_s[-1])
    out["duration_s"] = float(tr.t_s[-1] - tr.t_s[0])
    out["max_position_error"] = float(np.sqrt(pos_err_norm2.max()))
    out["rms_position_error"] = float(np.sqrt(pos_err_norm2.mean()))
    return out


def write_metrics(run: Run, path: str | os.PathLike | None = None) -> dict[str, float | int]:
    """Compute the metrics and write them to ``path`` (default: ``metrics.json`` in the run
    directory), atomically; non-finite values (a crashed run) are written as null."""
    metrics = compute_metrics(run)
    if run.incomplete:
        metrics["incomplete"] = run.incomplete  # type: ignore[assignment]
    write_json_atomic(Path(path) if path is not None else run.path / METRICS_NAME, metrics)
    return metrics
