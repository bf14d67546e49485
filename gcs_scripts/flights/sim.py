"""``morphquad sim``: the paper's scenarios flown offline, written as run directories.

    morphquad sim square --controller st --out DIR      one run: streams, metrics, figures
    morphquad sim compare --out DIR                     every controller on both scenarios in
                                                        both worlds: Tables 5, 6 and the
                                                        realistic world's tables
    morphquad sim compare --world paper --out DIR       only the paper world's Tables 5, 6
    morphquad sim chattering --out DIR                  st's sign terms explicit vs implicit

The flight itself is the ``sitl`` package's (``sitl.offline``): no sockets, no pacing, the same
1 ms loop as the SITL. This module writes the run directory and hands it to the report.

``compare`` flies the paper world with the paper's gains (Tables 5 and 6, bit for bit) into
DIR, and the realistic world with the robust gains (docs/gains.md) into DIR/realistic, and
prints the realistic tables after the paper's (``--world`` flies one of them, ``--gains`` one
preset in both); a flight that crashes there is a row saying when and why (a result, so the
exit status is 1 only for a crash in the paper world or of a single run).
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import replace
from datetime import datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from autopilot.controllers import GAIN_PRESETS, controller_names, describe, gain_preset
from autopilot.params import ParamTable, parse_assignment
from autopilot.vehicle import onboard_specs
from autopilot.wire import RECORD_VERSION
from gcs_scripts.analysis.flight_log import write_flight_log
from gcs_scripts.flights import chattering
from gcs_scripts.report import tables
from gcs_scripts.report.report import write_report
from gcs_scripts.runs.rundir import RunDirError, RunWriter, open_run
from sitl.config import SimConfig, load_config
from sitl.offline import OfflineResult, compile_kernels, run_offline
from sitl.scenarios import SCENARIOS, Scenario, scenario
from sitl.worlds import BOTH, PAPER, REALISTIC, WORLDS

COMPARE = "compare"
CHATTERING = "chattering"  #: st's explicit and implicit sign terms (flights.chattering)
SWEEP = "baseline-sweep"  #: the st/classical ratio against the baseline's tuning (flights.sweep)


def package_version() -> str:
    try:
        return version("morphquad")
    except PackageNotFoundError:
        return "unknown"


def _param_assignment(text: str) -> tuple[str, float]:
    try:
        return parse_assignment(text, onboard_specs())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", choices=[*SCENARIOS, COMPARE, CHATTERING, SWEEP],
                        help="the paper's scenario 1 (square), 2 (circle), both with every "
                             "controller (compare), or both with st's sign terms discretised "
                             "explicitly and implicitly, ST_DISC=0 and 1 (chattering: total "
                             "variation of U2..U4 and of the rotor commands, MSE_position), or "
                             "baseline-sweep: st's lambda1 and the classical c swept together "
                             "on x, y, z (1 to 40), printing the classical/st MSE_position "
                             "ratio at the paper's tuning beside the ratio at the baseline's "
                             "best (docs/gains.md)")
    names = controller_names()
    parser.add_argument("--controller", choices=names, default=names[0],
                        help=f"{describe()} (default: %(default)s; compare flies them all, "
                             "chattering flies st)")
    parser.add_argument("--out", type=Path, default=None,
                        help="run directory to create (default: runs/sim-<what>-<time>)")
    parser.add_argument("--params", type=Path, default=None, metavar="FILE",
                        help="TOML file overriding the simulated world (sitl/default.toml "
                             "lists every field)")
    parser.add_argument("--set", type=_param_assignment, action="append", default=[],
                        metavar="NAME=VALUE", help="on-board parameter, e.g. CTL_KAP_YAW=8000")
    parser.add_argument("--world", choices=[*WORLDS, BOTH], default=None,
                        help="the simulated world (sitl/worlds.py): paper (the paper's, Tables "
                             "5 and 6 bit for bit), realistic (rotor chain, wind, sensors, the "
                             "fidelity terms, a model mismatch), or both (compare only: the "
                             "realistic tables after the paper's); default: the --params "
                             "file's world, else paper; compare: both")
    parser.add_argument("--gains", choices=GAIN_PRESETS, default=None,
                        help="the controllers' gain preset: paper (Table 4, Tables 5 and 6 bit "
                             "for bit) or robust (derived for the realistic world: "
                             "docs/gains.md); --set changes single gains over it; default: the "
                             "--params file's gains, else the world's (paper in the paper "
                             "world, robust in the realistic one)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of random disturbances (default: the parameter file's, 0)")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--no-ulog", action="store_true",
                        help="skip flight.ulg, the PX4 log of the run (docs/analysis.md)")
    parser.add_argument("--jobs", type=int, default=2,
                        help="runs in parallel for compare (default: %(default)s)")


def fly_to_directory(
    scenario_name: str | Scenario, controller: str, out: Path, config: SimConfig,
    params: dict[str, float], figures: bool, progress: bool = False, ulog: bool = True,
) -> tuple[OfflineResult, dict]:
    """One offline run of a scenario (by name, or itself: a campaign's may be cut short)
    written into the new run directory ``out``, then reported (and written as ``flight.ulg``
    unless ``ulog`` is False)."""
    scen = scenario(scenario_name) if isinstance(scenario_name, str) else scenario_name
    manifest = {
        "kind": "sim", "scenario": scen.name, "controller": controller,
        "description": scen.description, "seed": config.seed, "speed": 0, "sysid": 1,
        "version": package_version(), "record_version": RECORD_VERSION,
        "parameters": {**dict(ParamTable(onboard_specs()).items()),
                       **gain_preset(config.gains), **params},
        "sim_config": config.to_dict(),
    }

    def show(fraction: float) -> None:
        print(f"\r  {scen.name}/{controller}: {fraction:4.0%} of {scen.duration_s:.0f} s",
              end="", file=sys.stderr, flush=True)

    with RunWriter(out, manifest) as writer:
        result = run_offline(scen, controller, config, params, writer.write,
                             show if progress else None)
        if progress:
            print(file=sys.stderr)
        manifest["result"] = {
            "ticks": result.ticks, "sim_s": result.sim_s, "wall_s": round(result.wall_s, 3),
            "real_time_factor": round(result.real_time_factor, 1), "crashed": result.crashed,
            "crash_reason": result.crash_reason, "refused_folds": result.refused_folds,
            "path": result.path,
        }
        writer.close(manifest)
    run = writer.run()  # its streams mapped, not read back; one Run for the ULog and report
    if not ulog:
        return result, write_report(run, figures=figures)
    # The ULog is written beside the report: its heavy parts (numpy, the compiled frame
    # conversion and gather) release the GIL, so on two cores the two overlap; both files
    # are complete when this returns.
    with ThreadPoolExecutor(max_workers=1) as pool:
        flight_log = pool.submit(write_flight_log, run)
        metrics = write_report(run, figures=figures)
        flight_log.result()
    return result, metrics


def fly_job(args: tuple) -> tuple[str, str, OfflineResult, dict]:
    """One run of a pool: (scenario, controller, out, config, params, figures, ulog) ->
    (scenario, controller, result, metrics)."""
    scenario_name, controller, out, config, params, figures, ulog = args
    compile_kernels()  # a worker process loads them from the cache before the clock starts
    result, metrics = fly_to_directory(scenario_name, controller, out, config, params, figures,
                                       ulog=ulog)
    return scenario_name, controller, result, metrics


def crash_text(result: OfflineResult) -> str:
    """When and why a flight crashed."""
    return f"at {result.sim_s:.1f} s: {result.crash_reason}"


def table_metrics(result: OfflineResult, metrics: dict) -> dict:
    """A flight's entry in the comparison tables: its metrics, with when and why it crashed."""
    return {**metrics, tables.CRASH_KEY: crash_text(result)} if result.crashed else metrics


def _line(result: OfflineResult, metrics: dict, out: Path) -> str:
    state = f"CRASHED {crash_text(result)}" if result.crashed else "ok"
    return (f"{result.scenario}/{result.controller}: {result.sim_s:.0f} s simulated in "
            f"{result.wall_s:.1f} s ({result.real_time_factor:.0f}x real time), "
            f"MSE_position {metrics['mse_position']:.3g}, MSE_attitude "
            f"{metrics['mse_attitude']:.3g}, MSI {metrics['msi']:.2f} [{state}] -> {out}"
            f"\n  path: {result.path}")


def _compare(args: argparse.Namespace, out: Path, configs: list[SimConfig],
             params: dict) -> int:
    """Every controller on both scenarios in each world of ``configs``: the first world's runs
    in ``out``, the others' in ``out/<world>``; the tables of each world, one after the other."""
    names = controller_names()
    homes = [out if i == 0 else out / config.world for i, config in enumerate(configs)]
    jobs = [(s, c, home / f"{s}-{c}", config, params, not args.no_figures, not args.no_ulog)
            for home, config in zip(homes, configs, strict=True)
            for s in SCENARIOS for c in names]
    out.mkdir(parents=True, exist_ok=True)
    print(f"flying {len(jobs)} offline runs into {out} ...", file=sys.stderr)
    results: dict[Path, dict[str, dict[str, dict]]] = {home: {} for home in homes}
    failed = False
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for job, (scen, ctl, result, metrics) in zip(jobs, pool.map(fly_job, jobs), strict=True):
            print(_line(result, metrics, job[2]), file=sys.stderr)
            failed |= result.crashed and job[3].world == PAPER
            results[job[2].parent].setdefault(scen, {})[ctl] = table_metrics(result, metrics)
    text = tables.write_comparisons(out, [(config.world, config.gains, {"offline": results[home]})
                                          for home, config in zip(homes, configs, strict=True)])
    if not args.no_figures:
        from gcs_scripts.report.figures import write_comparison_figures

        for home in homes:
            for scen in SCENARIOS:
                runs = {c: open_run(home / f"{scen}-{c}") for c in names}
                write_comparison_figures(runs, home / f"figures-{scen}")
    print(text)
    return 1 if failed else 0


def _chattering(args: argparse.Namespace, out: Path, config: SimConfig, params: dict) -> int:
    """st's sign terms explicit and implicit on both scenarios (``flights.chattering``); 1 if
    a flight of the paper world crashed."""
    jobs = chattering.jobs(out, config, params, not args.no_figures, not args.no_ulog)
    out.mkdir(parents=True, exist_ok=True)
    print(f"flying {len(jobs)} offline runs into {out} ...", file=sys.stderr)
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        flown = [(job, crash_text(result) if result.crashed else None, metrics)
                 for job, (_, _, result, metrics) in zip(jobs, pool.map(fly_job, jobs),
                                                         strict=True)]
    print(chattering.tabulate(flown, out, config.world))
    crashed = any(crash is not None for _, crash, _ in flown)
    return 1 if crashed and config.world == PAPER else 0


def run(args: argparse.Namespace) -> int:
    world = BOTH if args.world is None and args.scenario == COMPARE else args.world
    if world == BOTH and args.scenario != COMPARE:
        print("morphquad sim: --world both flies compare only (one run flies one world)",
              file=sys.stderr)
        return 2
    try:
        configs = [load_config(args.params, w) for w in
                   ((PAPER, REALISTIC) if world == BOTH else (world,))]
    except ValueError as exc:
        print(f"morphquad sim: {exc}", file=sys.stderr)
        return 2
    if args.seed is not None:
        if args.seed < 0:
            print("morphquad sim: --seed must be >= 0", file=sys.stderr)
            return 2
        configs = [replace(config, seed=args.seed) for config in configs]
    if args.gains is not None:
        configs = [replace(config, gains=args.gains) for config in configs]
    params = dict(args.set)
    if args.scenario == CHATTERING:
        if (reason := chattering.refusal(params)) is not None:
            print(f"morphquad sim: {reason}", file=sys.stderr)
            return 2
    what = (args.scenario if args.scenario in (COMPARE, CHATTERING)
            else f"{args.scenario}-{args.controller}")
    out = args.out or Path("runs") / f"sim-{what}-{datetime.now():%Y%m%d-%H%M%S}"
    started = time.perf_counter()
    print("loading the numerical kernels (compiled on the first run, then cached) ...",
          file=sys.stderr, flush=True)
    compile_s = compile_kernels()
    if compile_s > 2.0:
        print(f"  compiled in {compile_s:.0f} s", file=sys.stderr)
    try:
        if args.scenario == SWEEP:
            from gcs_scripts.flights import sweep

            status = sweep.run(configs[0], params, list(SCENARIOS), args.jobs)
        elif args.scenario == COMPARE:
            status = _compare(args, out, configs, params)
        elif args.scenario == CHATTERING:
            status = _chattering(args, out, configs[0], params)
        else:
            result, metrics = fly_to_directory(args.scenario, args.controller, out, configs[0],
                                               params, not args.no_figures, progress=True,
                                               ulog=not args.no_ulog)
            print(_line(result, metrics, out))
            status = 1 if result.crashed else 0
    except RunDirError as exc:
        print(f"morphquad sim: {exc}", file=sys.stderr)
        return 1
    print(f"done in {time.perf_counter() - started:.1f} s", file=sys.stderr)
    return status
