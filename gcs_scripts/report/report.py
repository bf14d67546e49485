"""``morphquad report``: eq. (84) metrics and paper-style figures of a run directory.

    morphquad report RUN_DIR                 metrics.json + figures/*.png, short summary
    morphquad report RUN_DIR --json          print the metrics as JSON instead
    morphquad report RUN_DIR --compare OTHER overlay other runs, print the table beside the paper's
    morphquad report RUN_DIR --ulog          also (re)write flight.ulg (the run as a PX4 log)
    morphquad report RUN_DIR --rerun         also RUN_DIR/flight.rrd, to open with ``rerun``
    morphquad report CAMPAIGN_DIR            a campaign's summary and figures (morphquad campaign)

The same code reads an offline run and a captured SITL flight (docs/run-directory.md).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import sys
import warnings
from collections.abc import Iterable
from pathlib import Path

from gcs_scripts.report import tables
from gcs_scripts.report.metrics import HF_CUTOFF_HZ, METRICS_NAME, write_metrics
from gcs_scripts.runs.rundir import Run, RunDirError, open_run, strict_json

FIGURES_DIR = "figures"


def write_report(run_dir: str | os.PathLike | Run, figures: bool = True) -> dict:
    """Compute the metrics of a run (a directory, or a ``Run`` already open), write
    ``metrics.json`` and (unless ``figures`` is False) ``figures/*.png`` into it; returns the
    metrics. Raises ``RunDirError`` for a bad directory."""
    run = run_dir if isinstance(run_dir, Run) else open_run(run_dir)
    metrics = write_metrics(run)
    if figures:
        from gcs_scripts.report.figures import write_figures  # matplotlib only when drawing

        write_figures(run, run.path / FIGURES_DIR)
    return metrics


def collect_results(
    run_dirs: Iterable[str | os.PathLike],
) -> dict[str, dict[str, dict]]:
    """{scenario: {controller: metrics}} of several runs, from their manifests (``scenario``,
    ``controller``) and freshly computed metrics; ready for ``tables.format_text``."""
    results: dict[str, dict[str, dict]] = {}
    for d in run_dirs:
        run = open_run(d)
        scenario = str(run.manifest.get("scenario", run.path.name))
        controller = str(run.manifest.get("controller", "?"))
        results.setdefault(scenario, {})[controller] = write_metrics(run)
    return results


def _paper_value(run: Run, key: str) -> float | None:
    scenario, controller = run.manifest.get("scenario"), run.manifest.get("controller")
    return tables.PAPER.get(str(scenario), {}).get(str(controller), {}).get(key)


def _g(value: float) -> str:
    return f"{value:.4g}" if value is not None and math.isfinite(value) else "—"


def summary(run: Run, metrics: dict, figure_count: int) -> str:
    """A few lines for a terminal: what ran, eq. (84) beside the paper's value if it has one."""
    m = run.manifest
    what = ", ".join(str(m[k]) for k in ("kind", "scenario", "controller") if m.get(k))
    lines = [f"run        {run.path}" + (f"  ({what})" if what else "")]
    lines.append(f"samples    {metrics['n_samples']} over {metrics['duration_s']:.3f} s")
    for key, name, unit in (("mse_position", "MSE_pos", "m²"), ("mse_attitude", "MSE_att", "rad²"),
                            ("msi", "MSI", "")):
        paper = _paper_value(run, key)
        text = f"{name:<10} {metrics[key]:.6g} {unit}".rstrip()
        lines.append(text + (f"   (paper {paper})" if paper is not None else ""))
    lines.append(f"pos error  max {metrics['max_position_error']:.4g} m, "
                 f"RMS {metrics['rms_position_error']:.4g} m")
    lines.append(f"MSE_att    raw {_g(metrics['mse_attitude_raw'])} rad² (against eq. (60)'s "
                 f"angles; MSE_att above: the command-filtered ones), max error "
                 f"{_g(metrics['max_attitude_error_raw'])} rad")
    lines.append(f"chatter    TV U2/U3/U4 {_g(metrics['tv_u2'])}/{_g(metrics['tv_u3'])}/"
                 f"{_g(metrics['tv_u4'])} N·m/s, rotors {_g(metrics['tv_rotor'])} rad/s²; "
                 f"U4 above {HF_CUTOFF_HZ:g} Hz: {100 * metrics['hf_share_u4']:.1f} % of its power")
    lines.append(f"saturated  {100 * metrics['saturation_share']:.2f} % of the ticks; "
                 f"MSI_applied {_g(metrics['msi_applied'])}")
    crash = tables.crash_text(metrics)
    if crash:
        lines.append(f"CRASHED    {crash}")
    lost = {t: n for t in ("state", "reference", "control") if (n := run.lost_samples(t))}
    if lost:
        lines.append("lost       " + ", ".join(f"{t} {n}" for t, n in lost.items()))
    if run.incomplete:
        lines.append(f"INCOMPLETE {run.incomplete}")
    lines.append(f"wrote      {run.path / METRICS_NAME}"
                 + (f" and {figure_count} figures in {run.path / FIGURES_DIR}"
                    if figure_count else ""))
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``morphquad report`` arguments."""
    parser.add_argument("dir", metavar="DIR",
                        help="run directory (offline run or capture), or a campaign directory")
    parser.add_argument("--no-figures", action="store_true", help="write metrics.json only")
    parser.add_argument("--json", action="store_true",
                        help="print the metrics as JSON instead of the summary")
    parser.add_argument("--compare", metavar="OTHER", action="append", default=[],
                        help="another run directory to overlay (repeatable): comparison "
                        "figures in DIR/figures and a table beside the paper's")
    parser.add_argument("--ulog", action="store_true",
                        help="also (re)write DIR/flight.ulg, the run as a PX4 log")
    parser.add_argument("--rerun", action="store_true",
                        help="also write DIR/flight.rrd, the flight in 3-D and its time series "
                        "for Rerun's viewer (needs morphquad[view]; rerun DIR/flight.rrd)")


def _labels(runs: list[Run]) -> dict[str, Run]:
    """Legend labels: the controller names, made unique with the directory name if needed."""
    labels: dict[str, Run] = {}
    for run in runs:
        label = run.label
        if label in labels:
            label = f"{label} ({run.path.name})"
        labels[label] = run
    return labels


def _write_rrd(run: Run) -> os.PathLike:
    """``DIR/flight.rrd`` (``gcs_scripts.analysis.rerun_rundir``), Rerun's analytics off."""
    from gcs_scripts.analysis import rerun_log, rerun_rundir

    rerun_log.switch_analytics_off()
    return rerun_rundir.write_run_rrd(run)


def _report_campaign(args: argparse.Namespace) -> int:
    """A campaign directory (``morphquad campaign``): its summary and figures, from its table."""
    from gcs_scripts.campaign.report import write_summary

    if args.compare or args.ulog or args.rerun:
        print("morphquad report: --compare, --ulog and --rerun are for run directories; "
              f"{args.dir} is a campaign (morphquad campaign replay DIR ROW re-flies one row)",
              file=sys.stderr)
        return 1
    text = write_summary(args.dir, figures=not args.no_figures)
    if args.json:
        print((Path(args.dir) / "summary.json").read_text(encoding="utf-8"), end="")
    else:
        print(text)
    return 0


def _report(args: argparse.Namespace) -> int:
    from gcs_scripts.campaign.store import is_campaign_dir

    if is_campaign_dir(args.dir):
        return _report_campaign(args)
    if args.rerun and importlib.util.find_spec("rerun") is None:
        print("morphquad report: --rerun needs the Rerun SDK: pip install 'morphquad[view]'",
              file=sys.stderr)
        return 1
    run = open_run(args.dir)
    if run.incomplete:
        warnings.warn(f"{run.path}: {run.incomplete}", stacklevel=1)
    metrics = write_metrics(run)
    figure_count = 0
    others = [open_run(d) for d in args.compare]
    if not args.no_figures:
        from gcs_scripts.report.figures import write_comparison_figures, write_figures

        figure_count = len(write_figures(run, run.path / FIGURES_DIR))
        if others:
            figure_count += len(write_comparison_figures(_labels([run, *others]),
                                                         run.path / FIGURES_DIR))
    ulog = None
    if args.ulog:
        from gcs_scripts.analysis.flight_log import write_flight_log

        ulog = write_flight_log(run.path)
    rrd = _write_rrd(run) if args.rerun else None
    if args.json:
        print(json.dumps(strict_json(metrics), indent=1))
        return 0
    print(summary(run, metrics, figure_count))
    if ulog is not None:
        print(f"wrote      {ulog}")
    if rrd is not None:
        print(f"wrote      {rrd} (open it with: rerun {rrd})")
    if others:
        results: dict[str, dict[str, dict]] = {}
        for r in [run, *others]:
            scenario = str(r.manifest.get("scenario", r.path.name))
            results.setdefault(scenario, {})[r.label] = metrics if r is run else write_metrics(r)
        print()
        print(tables.format_text({"measured": results}))
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the subcommand: 0 on success, 1 (message on stderr) for a bad run directory."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            status = _report(args)
        except RunDirError as exc:
            print(f"morphquad report: error: {exc}", file=sys.stderr)
            status = 1
    for w in caught:
        print(f"morphquad report: warning: {w.message}", file=sys.stderr)
    return status


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m gcs_scripts.report.report``), same as ``morphquad report``."""
    parser = argparse.ArgumentParser(prog="morphquad report", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

