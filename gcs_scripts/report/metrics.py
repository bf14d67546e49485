"""The metrics of a run, from its 1 kHz samples: the paper's eq. (84) with its per-axis parts,
and what eq. (84) does not show (docs/run-directory.md lists every key).

    MSE_position = mean(ex² + ey² + ez²),   e = state.pos − reference.pos
    MSE_attitude = mean(eφ² + eθ² + eψ²),   e = state.euler − control.att_d (eψ wrapped to [−π, π])
    MSI          = mean(U1² + U2² + U3² + U4²),  U = control.u (as demanded)

MSE_attitude is the paper-table column: its desired roll and pitch are the command-filtered
ones (``mse_attitude_filtered`` is the same number under a name that says so);
``mse_attitude_raw`` measures against eq. (60)'s angles before the filter, recomputed by the
controller's own function (``Controller.unfiltered_tilt``) from the recorded ux, uy and yaw.

Chattering: the total variation per second of U2..U4 and of the rotor speed commands, and the
part of U2..U4 and of the rotor commands above ``HF_CUTOFF_HZ``. Saturation: the share of ticks
where the allocation had to cut the demand. Peak errors: the largest position and attitude
error. MSI_applied: eq. (84)'s MSI of the controls the rotor commands make (after saturation),
``U = M(σ) ω_cmd²`` with the autopilot's allocation matrix.

All are taken over the same N samples: the ticks where state, reference and control share a
``t_us`` (``Run.join``), i.e. each reference/control beside the state it was computed from:
the metric samples (``sitl.samples.MetricSamples``), taken from a run's records
(``run_samples``) or written by an offline flight that keeps no streams
(``run_offline(..., samples=True)``); ``sample_metrics`` computes every metric from them.
Every sample is used; nothing is downsampled here.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.airframe import Airframe, controls_of_speeds
from autopilot.allocation import SAT_CLIPPED, SAT_ROLL_PITCH, SAT_YAW
from autopilot.controllers import Controller, controllers
from autopilot.wire import EVENT_CRASH, EVENT_NUMERICAL, NUMERICAL_PLANT
from gcs_scripts.report.reductions import column_means, column_sums, row_sums
from gcs_scripts.runs.rundir import Run, RunDirError, write_json_atomic
from sitl.samples import MetricSamples, metric_samples

METRICS_NAME = "metrics.json"
POSITION_AXES = ("x", "y", "z")
ATTITUDE_AXES = ("roll", "pitch", "yaw")
#: Chattering is the power above this frequency [Hz]: the desired attitude holds nothing
#: faster (its command filter's corner is CTL_FILT_W = 40 rad/s, 6.4 Hz) and a motor does not
#: follow it (a 30 ms rotor lag is a 5.3 Hz corner), while the 1 kHz loop resolves it well
#: (Nyquist 500 Hz).
HF_CUTOFF_HZ = 10.0
#: Allocation flags that mean the demand was cut (autopilot.allocation): yaw or roll/pitch
#: scaled down, or speeds clipped (a damped inverse alone is not a saturation).
SATURATED = SAT_YAW | SAT_ROLL_PITCH | SAT_CLIPPED
TORQUES = ("u2", "u3", "u4")
#: The keys of ``compute_metrics``, in its order (a campaign's table has a column for each);
#: the eq. (84) ones first, as they always were.
METRIC_KEYS: tuple[str, ...] = (
    "mse_position", "mse_attitude", "msi",
    *(f"mse_{a}" for a in (*POSITION_AXES, *ATTITUDE_AXES)), *(f"msi_u{i}" for i in range(1, 5)),
    "n_samples", "t_start_s", "t_end_s", "duration_s", "max_position_error",
    "rms_position_error",
    "mse_attitude_filtered", "mse_attitude_raw", "max_attitude_error", "max_attitude_error_raw",
    *(f"tv_{u}" for u in TORQUES), "tv_rotor", "max_rotor_step",
    *(f"hf_rms_{u}" for u in TORQUES), "hf_rms_rotor", *(f"hf_share_{u}" for u in TORQUES),
    "saturation_share", "msi_applied",
)
#: The keys ``flight_outcome`` adds to ``metrics.json``: whether and when and why it crashed.
OUTCOME_KEYS = ("crashed", "crash_time_s", "crash_reason")


def wrap_pi(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [−π, π): a yaw error of 359° is an error of −1°."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def total_variation_rate(x: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Σ|x[k+1] − x[k]| over the samples, per second of ``t_s`` (per column of an (N, m)
    ``x``); NaN for fewer than two samples."""
    return _variation_rate(np.diff(x, axis=0), t_s)


def _variation_rate(steps: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """``total_variation_rate`` from the steps ``np.diff(x, axis=0)`` (computed once for the
    total variation and the largest step)."""
    span = float(t_s[-1] - t_s[0]) if t_s.size > 1 else 0.0
    if span <= 0.0:
        return np.full(np.shape(steps)[1:], math.nan)
    return column_sums(np.abs(steps)) / span


def high_frequency_part(x: np.ndarray, dt_s: float,
                        cutoff_hz: float = HF_CUTOFF_HZ) -> tuple[np.ndarray, np.ndarray]:
    """(RMS, share of the power) of the part of ``x`` above ``cutoff_hz``, per column of an
    (N, m) ``x`` sampled every ``dt_s``: the periodogram of x minus its mean (Parseval: the
    powers above and below add up to the variance). A constant signal has share 0."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[0]
    # Each column's transform over contiguous memory (along axis 0 of (N, m) it strides: ~2x
    # the time): x minus its mean written straight into (m, N) rows; the same transform of
    # the same numbers, so the same bits.
    centred = np.empty(x.shape[::-1])
    np.subtract(x.T, column_means(x)[:, np.newaxis], out=centred)
    spectrum = np.fft.rfft(centred, axis=1)
    # The power back in (bins, m) rows: its sums over the bins add in the same order as ever.
    power = np.empty(spectrum.shape[::-1])
    np.abs(spectrum.T, out=power)
    power **= 2
    # One-sided: every bin but DC (and Nyquist for even N) stands for two.
    power[1 : (n + 1) // 2] *= 2.0
    # The bins above the cutoff are the last ones (rfftfreq rises): a view, not a copy.
    first = int(np.searchsorted(np.fft.rfftfreq(n, dt_s), cutoff_hz, side="right"))
    hf, total = column_sums(power[first:]), column_sums(power)
    rms = np.sqrt(hf) / n
    share = np.divide(hf, total, out=np.zeros_like(hf), where=total > 0.0)
    return rms, share


@dataclass(frozen=True)
class Tracking:
    """The joined samples of a run and their tracking errors, row by row."""

    t_s: np.ndarray  #: (N,) simulation time [s]
    state: np.ndarray  #: (N,) state records
    reference: np.ndarray  #: (N,) reference records
    control: np.ndarray  #: (N,) control records
    e_pos: np.ndarray  #: (N, 3) state.pos − reference.pos [m]
    e_att: np.ndarray  #: (N, 3) state.euler − control.att_d, yaw wrapped [rad]


def _joined(run: Run) -> dict[str, np.ndarray]:
    """State, reference and control joined on ``t_us``; only the samples inside the
    manifest's ``window_us`` [first, last] when it has one (a SITL flight marks the scenario's
    part of a longer capture so)."""
    joined = run.join(("state", "reference", "control"))
    window = run.manifest.get("window_us")
    if window is not None:
        keep = (joined["t_us"] >= int(window[0])) & (joined["t_us"] <= int(window[1]))
        joined = {k: v[keep] for k, v in joined.items()}
    for topic, name in (("state", "pos"), ("state", "euler"), ("state", "sigma"),
                        ("reference", "pos"), ("control", "att_d"), ("control", "u")):
        run.field(topic, name)  # a clear error if an older/newer schema lacks a field
    if joined["t_us"].size == 0:
        raise RunDirError(
            f"{run.path}: state, reference and control share no t_us"
            + (f" inside window_us {window}" if window is not None else
               " (expected state stamped k+1 ms beside reference/control stamped k ms)")
        )
    return joined


def run_samples(run: Run) -> MetricSamples:
    """The metric samples of a run: its joined state, reference and control (``_joined``)."""
    joined = _joined(run)
    return metric_samples(joined["state"], joined["reference"], joined["control"])


def tracking_errors(ms: MetricSamples) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) state.pos − reference.pos and (N, 3) state.euler − control.att_d, yaw wrapped."""
    e_pos = ms.pos - ms.ref_pos
    e_att = ms.euler - ms.columns["att_d"]
    e_att[:, 2] = wrap_pi(e_att[:, 2])
    return e_pos, e_att


def tracking(run: Run) -> Tracking:
    """Join state, reference and control on ``t_us`` (inside the manifest's ``window_us``)
    and compute the tracking errors."""
    joined = _joined(run)
    e_pos, e_att = tracking_errors(metric_samples(joined["state"], joined["reference"],
                                                  joined["control"]))
    return Tracking(joined["t_us"] / 1e6, joined["state"], joined["reference"],
                    joined["control"], e_pos, e_att)


def _controller(manifest: dict) -> type[Controller] | None:
    name = manifest.get("controller")
    return next((c for c in controllers() if c.name == name), None)


def raw_attitude_error(ms: MetricSamples, e_att: np.ndarray, manifest: dict) -> np.ndarray:
    """(N, 3) state.euler − eq. (60)'s desired roll and pitch (before the command filter) and
    the desired yaw, yaw wrapped (``e_att``'s third column); NaN when the flight's controller
    is not installed here."""
    cls = _controller(manifest)
    if cls is None:
        return np.full_like(e_att, math.nan)
    tilt = cls.unfiltered_tilt(ms.control, manifest.get("parameters") or {})
    e = e_att.copy()
    e[:, :2] = ms.euler[:, :2] - tilt
    return e


def believed_airframe(manifest: dict) -> Airframe:
    """The airframe the autopilot was told (the manifest's ``sim_config``; the default one
    for a flight that does not say)."""
    config = manifest.get("sim_config") or {}
    fields = config.get("believed") or config.get("airframe")
    return Airframe(**fields) if fields else Airframe()


def applied_controls(ms: MetricSamples, u: np.ndarray, manifest: dict) -> np.ndarray:
    """(N, 4) the U1..U4 the rotor speed commands make after the allocation's saturation, with
    the autopilot's allocation matrix at the recorded arm angles. On a tick without any
    allocation flag the mixer inverted M exactly, so they are the demanded U (``u``, the
    control records' U taken out) to rounding: only the flagged ticks are recomputed (a
    flight's geometry at every tick costs ~40 ms)."""
    applied = np.array(u, dtype=np.float64)
    flagged = np.flatnonzero(ms.columns["saturation"] != 0)
    if flagged.size:
        applied[flagged] = controls_of_speeds(
            np.ascontiguousarray(ms.sigma[flagged], dtype=np.float64),
            np.ascontiguousarray(ms.columns["omega_cmd"][flagged], dtype=np.float64),
            believed_airframe(manifest).packed())
    return applied


def compute_metrics(run: Run) -> dict[str, float | int]:
    """Every metric of ``METRIC_KEYS`` of a run (``sample_metrics`` of ``run_samples``)."""
    return sample_metrics(run_samples(run), run.manifest)


def sample_metrics(ms: MetricSamples, manifest: dict) -> dict[str, float | int]:
    """Every metric of ``METRIC_KEYS`` as a plain dict of numbers (their meaning: the module
    docstring and docs/run-directory.md), from a flight's metric samples and its manifest
    (controller, parameters, sim_config); ValueError for no samples."""
    if len(ms) == 0:
        raise ValueError("no metric samples (the flight made no tick)")
    t_s = ms.t_us / 1e6
    e_pos, e_att = tracking_errors(ms)
    u, omega = ms.columns["u"], ms.columns["omega_cmd"]
    e_pos2, e_att2 = e_pos**2, e_att**2
    # Sums over the rows and the columns in numpy's order, faster (gcs_scripts.report.reductions).
    mse_pos_axes = column_means(e_pos2)
    mse_att_axes = column_means(e_att2)
    msi_axes = column_means(u**2)
    pos_err_norm2 = row_sums(e_pos2)
    out: dict[str, float | int] = {
        "mse_position": float(mse_pos_axes.sum()),
        "mse_attitude": float(mse_att_axes.sum()),
        "msi": float(msi_axes.sum()),
    }
    out.update({f"mse_{a}": float(v) for a, v in zip(POSITION_AXES, mse_pos_axes, strict=True)})
    out.update({f"mse_{a}": float(v) for a, v in zip(ATTITUDE_AXES, mse_att_axes, strict=True)})
    out.update({f"msi_u{i + 1}": float(v) for i, v in enumerate(msi_axes)})
    out["n_samples"] = int(t_s.size)
    out["t_start_s"] = float(t_s[0])
    out["t_end_s"] = float(t_s[-1])
    out["duration_s"] = float(t_s[-1] - t_s[0])
    out["max_position_error"] = float(np.sqrt(pos_err_norm2.max()))
    out["rms_position_error"] = float(np.sqrt(pos_err_norm2.mean()))

    e_raw2 = raw_attitude_error(ms, e_att, manifest) ** 2
    out["mse_attitude_filtered"] = out["mse_attitude"]
    out["mse_attitude_raw"] = float(column_means(e_raw2).sum())
    out["max_attitude_error"] = float(np.sqrt(row_sums(e_att2).max()))
    out["max_attitude_error_raw"] = float(np.sqrt(row_sums(e_raw2).max()))

    omega_steps = np.diff(omega, axis=0)
    tv = total_variation_rate(u[:, 1:], t_s)
    out.update({f"tv_{name}": float(v) for name, v in zip(TORQUES, tv, strict=True)})
    out["tv_rotor"] = float(_variation_rate(omega_steps, t_s).mean())
    out["max_rotor_step"] = (float(np.abs(omega_steps).max()) if t_s.size > 1
                             else math.nan)
    dt_s = float(np.median(np.diff(t_s))) if t_s.size > 1 else 1e-3
    # The torques' and the rotor commands' spectra in one transform of the seven columns.
    rms, share = high_frequency_part(np.concatenate([u[:, 1:], omega], axis=1), dt_s)
    out.update({f"hf_rms_{name}": float(v) for name, v in zip(TORQUES, rms[:3], strict=True)})
    out["hf_rms_rotor"] = float(rms[3:].mean())
    out.update({f"hf_share_{name}": float(v)
                for name, v in zip(TORQUES, share[:3], strict=True)})
    out["saturation_share"] = float(np.mean((ms.columns["saturation"] & SATURATED) != 0))
    out["msi_applied"] = float(column_means(applied_controls(ms, u, manifest) ** 2).sum())
    return out


def flight_outcome(run: Run) -> dict[str, bool | float | str | None]:
    """Whether the flight crashed, and when [s] and why: the offline run's result in the
    manifest, else the first crash event of the event stream (a SITL capture); no crash:
    ``crashed`` False and the others None."""
    result = run.manifest.get("result") or {}
    if "crashed" in result:
        if not result["crashed"]:
            return {"crashed": False, "crash_time_s": None, "crash_reason": None}
        return {"crashed": True, "crash_time_s": float(result["sim_s"]),
                "crash_reason": str(result.get("crash_reason") or "")}
    if "event" in run.topics:
        events = run.stream("event")
        crash = (events["kind"] == EVENT_CRASH) | (
            (events["kind"] == EVENT_NUMERICAL) & (events["value"] == NUMERICAL_PLANT))
        if crash.any():
            first = events[np.flatnonzero(crash)[0]]
            return {"crashed": True, "crash_time_s": int(first["t_us"]) / 1e6,
                    "crash_reason": first["text"].decode("ascii", "replace")}
    return {"crashed": False, "crash_time_s": None, "crash_reason": None}


def flight_metrics(run: Run) -> dict[str, float | int | bool | str | None]:
    """What ``metrics.json`` holds: ``compute_metrics`` and ``flight_outcome`` in one dict
    (what another tool calls to judge a flight: e.g. ``crashed``, ``mse_position``,
    ``tv_u2``..``tv_u4``)."""
    return {**compute_metrics(run), **flight_outcome(run)}


def write_metrics(run: Run, path: str | os.PathLike | None = None) -> dict:
    """Compute ``flight_metrics`` and write them to ``path`` (default: ``metrics.json`` in the
    run directory), atomically; non-finite values (a crashed run) are written as null."""
    metrics = flight_metrics(run)
    if run.incomplete:
        metrics["incomplete"] = run.incomplete  # type: ignore[assignment]
    write_json_atomic(Path(path) if path is not None else run.path / METRICS_NAME, metrics)
    return metrics
