"""A campaign's summary per scenario and controller: success rate, and the mean, median and
95th percentile of the main metrics, each with a 95 % confidence interval.

Intervals: Wilson's for a success rate; Student's t for a mean; for a quantile the
distribution-free one from the order statistics (binomial), so no shape is assumed. The
metrics are summarised over the flights that succeeded (a crashed flight's metrics cover
only its part of the scenario); the success rate is over all flights.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

SUMMARY_METRICS = (("mse_position", "MSE_pos [m²]"), ("mse_attitude", "MSE_att [rad²]"),
                   ("msi", "MSI"), ("max_position_error", "max pos error [m]"),
                   ("mse_attitude_raw", "MSE_att_raw [rad²]"), ("tv_u4", "TV_U4 [N·m/s]"))
LEVEL = 0.95


def wilson(successes: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """Wilson's score interval of a proportion."""
    if n == 0:
        return (math.nan, math.nan)
    z = stats.norm.ppf(0.5 + level / 2)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    # exactly 0 or 1 at the ends (the formula's rounding would say 0.9999999999999999)
    return (0.0 if successes == 0 else max(0.0, centre - half),
            1.0 if successes == n else min(1.0, centre + half))


def mean_ci(x: np.ndarray, level: float = LEVEL) -> tuple[float, float, float]:
    """Mean and Student's t interval."""
    n = x.size
    if n == 0:
        return (math.nan, math.nan, math.nan)
    mean = float(x.mean())
    if n == 1:
        return (mean, math.nan, math.nan)
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return (mean, mean - half, mean + half)


def quantile_ci(x: np.ndarray, q: float, level: float = LEVEL) -> tuple[float, float, float]:
    """The q-quantile and its order-statistic interval (NaN bounds where n is too small to
    cover ``level``)."""
    n = x.size
    if n == 0:
        return (math.nan, math.nan, math.nan)
    s = np.sort(x)
    value = float(np.quantile(s, q))
    lo = int(stats.binom.ppf((1 - level) / 2, n, q))  # x_(lo) with 1-based lo, so s[lo - 1]
    hi = int(stats.binom.ppf(0.5 + level / 2, n, q)) + 1
    low = float(s[lo - 1]) if lo >= 1 else math.nan
    high = float(s[hi - 1]) if hi <= n else math.nan
    return (value, low, high)


def summarize(table: pd.DataFrame) -> list[dict[str, Any]]:
    """One entry per (scenario, controller), in the table's order."""
    out = []
    for (scen, ctl), group in table.groupby(["scenario", "controller"], sort=False):
        ok = group[group["success"]]
        n, k = len(group), int(group["success"].sum())
        entry: dict[str, Any] = {
            "scenario": scen, "controller": ctl, "flights": n, "succeeded": k,
            "success_rate": k / n if n else math.nan, "success_ci": wilson(k, n),
            "crashed": int(group["crashed"].sum()),
            "errors": int((group["error"] != "").sum()),
        }
        for key, _label in SUMMARY_METRICS:
            # NaN for a column a table written before the metric existed lacks
            x = ok[key].to_numpy(dtype=np.float64) if key in ok else np.empty(0)
            x = x[np.isfinite(x)]
            entry[key] = {"mean": mean_ci(x), "median": quantile_ci(x, 0.5),
                          "p95": quantile_ci(x, 0.95)}
        out.append(entry)
    return out


def _g(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:.3g}"


def _ci(t: tuple[float, float, float]) -> str:
    return f"{_g(t[0])} [{_g(t[1])}, {_g(t[2])}]"


def format_text(title: str, entries: list[dict[str, Any]], markdown: bool = False) -> str:
    """The summary as aligned text, or as Markdown tables."""
    head = ["scenario", "controller", "flights", "success [95% CI]", "crashed", "errors"]
    rows = [[e["scenario"], e["controller"], str(e["flights"]),
             f"{100 * e['success_rate']:.1f}% [{100 * e['success_ci'][0]:.1f}, "
             f"{100 * e['success_ci'][1]:.1f}]", str(e["crashed"]), str(e["errors"])]
            for e in entries]
    blocks = [(title, head, rows)]
    for key, label in SUMMARY_METRICS:
        mhead = ["scenario", "controller", f"{label}: mean [95% CI]", "median [95% CI]",
                 "p95 [95% CI]"]
        mrows = [[e["scenario"], e["controller"], _ci(e[key]["mean"]), _ci(e[key]["median"]),
                  _ci(e[key]["p95"])] for e in entries]
        blocks.append((f"{label}, over the flights that succeeded", mhead, mrows))
    parts = []
    for name, h, r in blocks:
        if markdown:
            lines = [f"**{name}**", "", "| " + " | ".join(h) + " |",
                     "|" + "|".join("---" for _ in h) + "|"]
            lines += ["| " + " | ".join(row) + " |" for row in r]
        else:
            widths = [max(len(x) for x in col) for col in zip(h, *r, strict=True)]
            lines = [name] + ["  ".join(x.ljust(w) for x, w in zip(row, widths, strict=True))
                              .rstrip() for row in (h, *r)]
        parts.append("\n".join(lines))
    return "\n\n".join(parts)
