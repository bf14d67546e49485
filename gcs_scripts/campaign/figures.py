"""A campaign's figures: the distribution of each main metric per controller, and the success
rate against the parameters that move it most.

matplotlib without pyplot (a ``Figure`` on an Agg canvas), as the report's figures. A
parameter's influence is how far the success rate moves between its quantile bins
(``influence``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from gcs_scripts.campaign.spec import CampaignSpec
from gcs_scripts.campaign.summary import SUMMARY_METRICS, wilson
from gcs_scripts.report.figures import RUN_COLOURS

DPI = 100
TOP_PARAMETERS = 3
BINS = 5


def _figure(size: tuple[float, float]) -> Figure:
    fig = Figure(figsize=size, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def metric_distributions(frame: pd.DataFrame, path: Path) -> Path:
    """One panel per main metric: a box per scenario and controller, successful flights."""
    ok = frame[frame["success"]]
    groups = list(frame.groupby(["scenario", "controller"], sort=False).groups)
    rows = math.ceil(len(SUMMARY_METRICS) / 2)
    fig = _figure((10.0, 3.5 * rows))
    axes = fig.subplots(rows, 2).ravel()[: len(SUMMARY_METRICS)]
    for ax, (key, label) in zip(axes, SUMMARY_METRICS, strict=True):
        data, labels = [], []
        for scen, ctl in groups:
            x = (ok[(ok["scenario"] == scen) & (ok["controller"] == ctl)][key].to_numpy(float)
                 if key in ok else np.empty(0))
            data.append(x[np.isfinite(x) & (x > 0)])
            labels.append(f"{scen}\n{ctl}")
        if any(d.size for d in data):
            box = ax.boxplot([d if d.size else [np.nan] for d in data], patch_artist=True,
                             showfliers=True)
            for patch, i in zip(box["boxes"], range(len(data)), strict=True):
                patch.set_facecolor(RUN_COLOURS[i % len(RUN_COLOURS)])
                patch.set_alpha(0.5)
            ax.set_yscale("log")
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
        ax.set_title(label, fontsize=10)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"distribution per controller ({len(ok)} of {len(frame)} flights succeeded)")
    fig.subplots_adjust(left=0.08, right=0.98, top=0.9, bottom=0.1, hspace=0.45, wspace=0.25)
    fig.savefig(path)
    return path


def _binned(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quantile-bin edges of ``x`` and the bin of each value."""
    edges = np.unique(np.quantile(x, np.linspace(0, 1, BINS + 1)))
    return edges, np.clip(np.searchsorted(edges, x, "right") - 1, 0, max(len(edges) - 2, 0))


def influence(frame: pd.DataFrame, spec: CampaignSpec) -> list[tuple[str, float]]:
    """(parameter, spread) of the numeric drawn parameters, most influential first: the spread
    is the highest minus the lowest success rate over the parameter's quantile bins, so an
    effect on both sides (a mass error either way) counts as much as a one-sided one; where
    every flight succeeded, the spread of the bins' median MSE_pos relative to the overall."""
    everyone = bool(frame["success"].all())
    scores = []
    for key, dist in spec.parameters.items():
        if not dist.numeric or frame[key].nunique() < 2:
            continue
        _, bins = _binned(frame[key].to_numpy(float))
        if everyone:
            medians = frame.groupby(bins)["mse_position"].median()
            spread = float((medians.max() - medians.min()) / frame["mse_position"].median())
        else:
            rates = frame.groupby(bins)["success"].mean()
            spread = float(rates.max() - rates.min())
        scores.append((key, spread if np.isfinite(spread) else 0.0))
    return sorted(scores, key=lambda s: -s[1])


def success_against_parameters(frame: pd.DataFrame, spec: CampaignSpec, path: Path
                               ) -> Path | None:
    """Success rate (Wilson 95 % interval) per quantile bin of the most influential
    parameters, one line per scenario and controller."""
    top = influence(frame, spec)[:TOP_PARAMETERS]
    if not top:
        return None
    fig = _figure((4.2 * len(top), 4.2))
    axes = np.atleast_1d(fig.subplots(1, len(top)))
    groups = list(frame.groupby(["scenario", "controller"], sort=False))
    for ax, (key, rho) in zip(axes, top, strict=True):
        edges, _ = _binned(frame[key].to_numpy(float))
        centres = 0.5 * (edges[1:] + edges[:-1])
        for i, ((scen, ctl), group) in enumerate(groups):
            bins = np.clip(np.searchsorted(edges, group[key].to_numpy(float), "right") - 1,
                           0, len(edges) - 2)
            rate, lo, hi = [], [], []
            for b in range(len(edges) - 1):
                ok = group["success"].to_numpy()[bins == b]
                n, k = ok.size, int(ok.sum())
                ci = wilson(k, n)
                rate.append(k / n if n else np.nan)
                lo.append(ci[0])
                hi.append(ci[1])
            rate_a = np.array(rate)
            ax.errorbar(centres, rate_a, yerr=[rate_a - np.array(lo), np.array(hi) - rate_a],
                        marker="o", capsize=3, color=RUN_COLOURS[i % len(RUN_COLOURS)],
                        label=f"{scen} {ctl}")
        unit = " (x base)" if spec.parameters[key].relative else ""
        ax.set_xlabel(f"{key}{unit}")
        ax.set_title(f"spread {rho:.2f}", fontsize=10)
        ax.set_ylim(-0.05, 1.05)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("success rate (95% CI)")
    axes[0].legend(fontsize=8)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.88, bottom=0.15, wspace=0.25)
    fig.suptitle("success rate against the most influential parameters")
    fig.savefig(path)
    return path


def write_figures(frame: pd.DataFrame, spec: CampaignSpec, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [metric_distributions(frame, out / "metrics.png")]
    influence_path = success_against_parameters(frame, spec, out / "success.png")
    if influence_path is not None:
        paths.append(influence_path)
    return paths
