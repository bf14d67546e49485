"""Paper-style PNG figures of a run (the paper's Figs 5-11) and overlays of several runs, e.g.
the proposed "st" controller against classical "backstepping" (the paper's Figs 12-17).

matplotlib is used without pyplot (a ``Figure`` on an Agg canvas): no display, no global
state, the same bytes for the same run. Lines with more than ``max_points`` samples are
thinned for drawing by keeping each bucket's minimum and maximum, so the chattering of U2/U3
stays visible; the metrics always use every sample.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from autopilot import wire
from gcs_scripts.report.metrics import Tracking, tracking
from gcs_scripts.runs.rundir import Run

MAX_POINTS = 4000  #: points drawn per line at most
DPI = 100
FIGSIZE = (9.0, 7.0)
DESIRED = {"color": "black", "linestyle": "--", "linewidth": 1.0}
ACTUAL = {"color": "tab:blue", "linewidth": 1.0}
#: Colours of the runs in an overlay, in the order of the dict given.
RUN_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:orange", "tab:purple", "tab:brown")


def envelope_indices(y: np.ndarray, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices of samples that keep the shape of ``y`` in at most about ``max_points`` points:
    the minimum and maximum of each bucket, in time order, plus the first and last sample."""
    n = y.shape[0]
    if n <= max_points:
        return np.arange(n)
    bucket = int(np.ceil(n / max(max_points // 2, 1)))
    nb = n // bucket
    blocks = y[: nb * bucket].reshape(nb, bucket)
    base = np.arange(nb) * bucket
    # argmin/argmax (not the nan- variants): a NaN of a crashed run is kept, not hidden.
    idx = np.concatenate(
        ([0, n - 1], base + np.argmin(blocks, axis=1), base + np.argmax(blocks, axis=1))
    )
    return np.unique(idx)


def _line(ax: Axes, t: np.ndarray, y: np.ndarray, max_points: int, **style: object) -> None:
    idx = envelope_indices(y, max_points)
    ax.plot(t[idx], y[idx], **style)


def _blank_figure() -> Figure:
    # Fixed margins rather than a layout engine: constrained layout costs half of the drawing
    # time, and these grids are always the same few shapes.
    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _new_figure(nrows: int = 1, ncols: int = 1) -> tuple[Figure, np.ndarray]:
    fig = _blank_figure()
    axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False).ravel()
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.08, top=0.9, hspace=0.12,
                        wspace=0.25 if ncols > 1 else 0.2)
    return fig, axes


def _title(run: Run) -> str:
    m = run.manifest
    parts = [str(m[k]) for k in ("scenario", "controller", "kind") if m.get(k)]
    return " · ".join(parts) or run.path.name


def _ncols(axes: np.ndarray) -> int:
    return axes[0].get_subplotspec().get_gridspec().ncols


def _finish(fig: Figure, axes: np.ndarray, title: str, xlabel: str = "time [s]") -> Figure:
    for ax in axes:
        ax.grid(True, linewidth=0.4, alpha=0.6)
    for ax in axes[-_ncols(axes):]:  # the bottom row
        ax.set_xlabel(xlabel)
    fig.suptitle(title)
    return fig


def configuration_segments(t: np.ndarray, config: np.ndarray) -> list[tuple[float, float, str]]:
    """(start, end, letter) of each stretch of constant ``reference.config``; id 0 (arms moving
    or set one by one) is shown as "–"."""
    if config.size == 0:
        return []
    starts = np.concatenate(([0], np.flatnonzero(np.diff(config.astype(np.int16))) + 1))
    ends = np.concatenate((starts[1:], [config.size - 1]))
    out = []
    for s, e in zip(starts, ends, strict=True):
        c = wire.CONFIG_BY_ID.get(int(config[s]))
        out.append((float(t[s]), float(t[e]), c.name if c else "–"))
    return out


def _annotate_configurations(axes: np.ndarray, tr: Tracking) -> str:
    """Mark configuration changes on every axis and letter them on the top row; returns a
    title suffix naming the configuration when it never changes."""
    segments = configuration_segments(tr.t_s, tr.reference["config"])
    if len(segments) == 1:
        return f" (configuration {segments[0][2]})"
    for ax in axes:
        for start, _end, _name in segments[1:]:
            ax.axvline(start, color="grey", linewidth=0.8, linestyle=":")
    for ax in axes[: _ncols(axes)]:  # the top row
        for start, end, name in segments:
            ax.text(0.5 * (start + end), 1.0, name, transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=9, fontweight="bold", color="dimgrey")
    return ""


# --- one figure per function: the paper's Figs 5-11 -------------------------------------------


def plot_path_3d(tr: Tracking, title: str, max_points: int = MAX_POINTS) -> Figure:
    """Fig. 5: absolute position, desired vs actual path in 3-D."""
    fig = _blank_figure()
    ax = fig.add_subplot(projection="3d")
    for pos, style, label in ((tr.reference["pos"], DESIRED, "desired"),
                              (tr.state["pos"], ACTUAL, "actual")):
        idx = np.arange(0, pos.shape[0], max(1, pos.shape[0] // max_points))
        ax.plot(pos[idx, 0], pos[idx, 1], pos[idx, 2], label=label, **style)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left")
    fig.suptitle(f"Absolute position — {title}")
    return fig


def _desired_vs_actual(
    tr: Tracking, desired: np.ndarray, actual: np.ndarray, labels: tuple[str, ...], caption: str,
    title: str, max_points: int, nrows: int, ncols: int = 1, configs: bool = False,
) -> Figure:
    fig, axes = _new_figure(nrows, ncols)
    for i, ax in enumerate(axes):
        _line(ax, tr.t_s, desired[:, i], max_points, label="desired", **DESIRED)
        _line(ax, tr.t_s, actual[:, i], max_points, label="actual", **ACTUAL)
        ax.set_ylabel(labels[i])
    axes[0].legend(loc="best", fontsize=8)
    suffix = _annotate_configurations(axes, tr) if configs else ""
    return _finish(fig, axes, f"{caption} — {title}{suffix}")


def plot_positions(tr: Tracking, title: str, max_points: int = MAX_POINTS) -> Figure:
    """Fig. 6: trajectory of positions x, y, z, desired vs actual."""
    return _desired_vs_actual(tr, tr.reference["pos"], tr.state["pos"],
                              ("x [m]", "y [m]", "z [m]"), "Trajectory of positions", title,
                              max_points, 3)


def plot_euler(tr: Tracking, title: str, max_points: int = MAX_POINTS) -> Figure:
    """Fig. 7: Euler angles, desired (control.att_d) vs actual."""
    return _desired_vs_actual(tr, tr.control["att_d"], tr.state["euler"],
                              ("φ roll [rad]", "θ pitch [rad]", "ψ yaw [rad]"), "Euler angles",
                              title, max_points, 3)


def _errors(tr: Tracking, err: np.ndarray, labels: tuple[str, ...], caption: str, title: str,
            max_points: int) -> Figure:
    fig, axes = _new_figure(3, 1)
    for i, ax in enumerate(axes):
        _line(ax, tr.t_s, err[:, i], max_points, **ACTUAL)
        ax.axhline(0.0, color="black", linewidth=0.6)
        ax.set_ylabel(labels[i])
    return _finish(fig, axes, f"{caption} — {title}")


def plot_position_errors(tr: Tracking, title: str, max_points: int = MAX_POINTS) -> Figure:
    """Fig. 8: tracking errors of x, y, z."""
    return _errors(tr, tr.e_pos, ("e_x [m]", "e_y [m]", "e_z [m]"), "Tracking errors", title,
                   max_points)


def plot_attitude_errors(tr: Tracking, title: str, max_points: int = MAX_POINTS) -> Figure:
    """Fig. 9: attitude errors of roll, pitch, yaw (yaw wrapped)."""
    return _errors(tr, tr.e_att, ("e_φ [rad]", "e_θ [rad]", "e_ψ [rad]"), "Attitude errors",
                   title, max_points)


U_LABELS = ("U1 [N]", "U2 [N m]", "U3 [N m]", "U4 [N m]")


def plot_control(tr: Tracking, title: str, max_points: int = MAX_POINTS) -> Figure:
    """Fig. 10: control signals U1..U4."""
    fig, axes = _new_figure(4, 1)
    for i, ax in enumerate(axes):
        _line(ax, tr.t_s, tr.control["u"][:, i], max_points, **ACTUAL)
        ax.set_ylabel(U_LABELS[i])
    return _finish(fig, axes, f"Control signals — {title}")


def plot_servos(tr: Tracking, title: str, max_points: int = MAX_POINTS) -> Figure:
    """Fig. 11: servomotor outputs, arm angles σ1..σ4 against their set points, with the
    configuration letters where ``reference.config`` changes."""
    return _desired_vs_actual(tr, tr.reference["sigma"], tr.state["sigma"],
                              tuple(f"σ{i} [rad]" for i in range(1, 5)), "Servomotor outputs",
                              title, max_points, 2, 2, configs=True)


def plot_rotor_speeds(tr: Tracking, title: str, max_points: int = MAX_POINTS) -> Figure:
    """Rotor speeds ω1..ω4, commanded (after allocation) vs actual."""
    fig, axes = _new_figure(2, 2)
    for i, ax in enumerate(axes):
        _line(ax, tr.t_s, tr.control["omega_cmd"][:, i], max_points, label="commanded",
              **DESIRED)
        _line(ax, tr.t_s, tr.state["omega"][:, i], max_points, label="actual", **ACTUAL)
        ax.set_ylabel(f"ω{i + 1} [rad/s]")
    axes[0].legend(loc="best", fontsize=8)
    suffix = _annotate_configurations(axes, tr)
    return _finish(fig, axes, f"Rotor speeds — {title}{suffix}")


FigureFn = Callable[[Tracking, str, int], Figure]
#: file stem -> figure function, in the paper's order.
FIGURES: dict[str, FigureFn] = {
    "fig05_path3d": plot_path_3d,
    "fig06_positions": plot_positions,
    "fig07_euler": plot_euler,
    "fig08_position_errors": plot_position_errors,
    "fig09_attitude_errors": plot_attitude_errors,
    "fig10_control": plot_control,
    "fig11_servos": plot_servos,
    "rotor_speeds": plot_rotor_speeds,
}


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    return path


def write_figures(
    run: Run, outdir: str | os.PathLike, max_points: int = MAX_POINTS
) -> list[Path]:
    """Write every figure of ``FIGURES`` as ``<outdir>/<stem>.png``; returns the paths."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    tr, title = tracking(run), _title(run)
    return [_save(fn(tr, title, max_points), out / f"{stem}.png") for stem, fn in FIGURES.items()]


# --- overlays of several runs: the paper's Figs 12-17 -----------------------------------------


def compare_path_3d(trs: Mapping[str, Tracking], max_points: int = MAX_POINTS) -> Figure:
    """The desired path (of the first run) and every run's actual path in 3-D."""
    fig = _blank_figure()
    ax = fig.add_subplot(projection="3d")
    first = next(iter(trs.values()))
    ref = first.reference["pos"]
    step = max(1, ref.shape[0] // max_points)
    ax.plot(ref[::step, 0], ref[::step, 1], ref[::step, 2], label="desired", **DESIRED)
    for (label, tr), colour in zip(trs.items(), RUN_COLOURS, strict=False):
        pos = tr.state["pos"][:: max(1, tr.t_s.size // max_points)]
        ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], color=colour, linewidth=1.0, label=label)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left")
    fig.suptitle("Absolute position")
    return fig


def _compare_channels(
    trs: Mapping[str, Tracking], get: Callable[[Tracking], np.ndarray],
    desired: Callable[[Tracking], np.ndarray] | None, labels: tuple[str, ...], caption: str,
    max_points: int,
) -> Figure:
    fig, axes = _new_figure(len(labels), 1)
    first = next(iter(trs.values()))
    for i, ax in enumerate(axes):
        if desired is not None:
            _line(ax, first.t_s, desired(first)[:, i], max_points, label="desired", **DESIRED)
        for (label, tr), colour in zip(trs.items(), RUN_COLOURS, strict=False):
            _line(ax, tr.t_s, get(tr)[:, i], max_points, color=colour, linewidth=1.0, alpha=0.8,
                  label=label)
        ax.set_ylabel(labels[i])
    axes[0].legend(loc="best", fontsize=8)
    return _finish(fig, axes, caption)


def compare_positions(trs: Mapping[str, Tracking], max_points: int = MAX_POINTS) -> Figure:
    return _compare_channels(trs, lambda tr: tr.state["pos"], lambda tr: tr.reference["pos"],
                             ("x [m]", "y [m]", "z [m]"), "Trajectory of positions", max_points)


def compare_euler(trs: Mapping[str, Tracking], max_points: int = MAX_POINTS) -> Figure:
    return _compare_channels(trs, lambda tr: tr.state["euler"], None,
                             ("φ roll [rad]", "θ pitch [rad]", "ψ yaw [rad]"), "Euler angles",
                             max_points)


def compare_position_errors(trs: Mapping[str, Tracking], max_points: int = MAX_POINTS) -> Figure:
    return _compare_channels(trs, lambda tr: tr.e_pos, None, ("e_x [m]", "e_y [m]", "e_z [m]"),
                             "Tracking errors", max_points)


def compare_attitude_errors(trs: Mapping[str, Tracking], max_points: int = MAX_POINTS) -> Figure:
    return _compare_channels(trs, lambda tr: tr.e_att, None,
                             ("e_φ [rad]", "e_θ [rad]", "e_ψ [rad]"), "Attitude errors",
                             max_points)


def compare_control(trs: Mapping[str, Tracking], max_points: int = MAX_POINTS) -> Figure:
    return _compare_channels(trs, lambda tr: tr.control["u"], None, U_LABELS, "Control signals",
                             max_points)


COMPARISON_FIGURES: dict[str, Callable[[Mapping[str, Tracking], int], Figure]] = {
    "compare_path3d": compare_path_3d,
    "compare_positions": compare_positions,
    "compare_euler": compare_euler,
    "compare_position_errors": compare_position_errors,
    "compare_attitude_errors": compare_attitude_errors,
    "compare_control": compare_control,
}


def write_comparison_figures(
    runs: Mapping[str, Run], outdir: str | os.PathLike, max_points: int = MAX_POINTS
) -> list[Path]:
    """Overlay the runs (label -> run, e.g. {"st": ..., "backstepping": ...}; the desired
    signals are taken from the first) as ``<outdir>/compare_*.png``; returns the paths."""
    if not runs:
        raise ValueError("write_comparison_figures needs at least one run")
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    trs = {label: tracking(run) for label, run in runs.items()}
    return [_save(fn(trs, max_points), out / f"{stem}.png")
            for stem, fn in COMPARISON_FIGURES.items()]
