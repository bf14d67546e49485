"""``morphquad bench``: the speed figures, measured on the real code paths and printed as tables.

Sections: ``offline`` (cost of one plant step, one autopilot step, a whole recorded tick, and
the real-time factor of the paper's scenarios), ``sitl`` (pacing lag, overruns, CPU share and
the real-time factor with MAVLink on), ``bus`` (Zenoh publish cost, latency, losses) and
``flood`` (a hovering ``--speed 1`` vehicle flooded on one link: its speed, lag and drops,
and the answers a client on the other link still gets).
Each figure is the median of several repeats in one run; the machine is shared and noisy, so
compare ratios measured together rather than numbers from different runs.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

import numpy as np

from gcs_scripts.bench import Figures, Row

#: section -> (module, function(quick, figures) -> rows); a section is imported when it runs.
SECTIONS = {
    "offline": ("gcs_scripts.bench.offline", "offline_benchmarks"),
    "sitl": ("gcs_scripts.bench.sitl_process", "sitl_benchmarks"),
    "bus": ("gcs_scripts.bench.state_bus", "bus_benchmarks"),
    "flood": ("gcs_scripts.bench.flood", "flood_benchmarks"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--only", default=",".join(SECTIONS),
                        help="comma-separated sections to run (default: %(default)s)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats, shorter runs")
    parser.add_argument("--json", action="store_true",
                        help="print the figures as one JSON object instead of tables")


def _print(section: str, rows: list[Row]) -> None:
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    print(f"\n== {section} ==")
    for figure, value, note in rows:
        print(f"{figure:<{widths[0]}}  {value:>{widths[1]}}  {note}")


def run(args: argparse.Namespace) -> int:
    wanted = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = [s for s in wanted if s not in SECTIONS]
    if unknown or not wanted:
        print(f"morphquad bench: unknown section(s) {', '.join(unknown) or '(none given)'} "
              f"(choose from {', '.join(SECTIONS)})", file=sys.stderr)
        return 2
    np.seterr(all="ignore")
    figures: Figures = {}
    for section in wanted:
        module_name, function = SECTIONS[section]
        rows = getattr(importlib.import_module(module_name), function)(quick=args.quick,
                                                                       figures=figures)
        if not args.json:
            _print(section, rows)
    if args.json:
        print(json.dumps({k: round(v, 3) for k, v in figures.items()}, indent=1))
    return 0
