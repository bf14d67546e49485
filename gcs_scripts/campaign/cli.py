"""``morphquad campaign``: Monte Carlo campaigns of offline flights on Dask (docs/campaigns.md).

    morphquad campaign SPEC.toml --out DIR              fly every flight of the spec into DIR
    morphquad campaign SPEC.toml --out DIR --resume     fly only what DIR is missing
    morphquad campaign SPEC.toml --out DIR --scheduler tcp://HOST:8786   on a Dask cluster
    morphquad campaign replay DIR ROW --out RUN         re-fly one row with full streams
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from gcs_scripts.campaign.spec import CampaignSpec, SpecError, load_spec, parse_spec
from gcs_scripts.campaign.store import CAMPAIGN_NAME, is_campaign_dir, read_campaign
from gcs_scripts.runs.rundir import RunDirError, write_json_atomic

REPLAY = "replay"
USAGE = """morphquad campaign SPEC_FILE --out DIR [--resume] [--scheduler tcp://HOST:PORT]
                          [--workers N] [--batch N] [--quiet] [--no-figures]
       morphquad campaign replay DIR ROW --out RUN [--no-figures]"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.usage = USAGE
    parser.description = (
        "Fly a Monte Carlo campaign: every flight of SPEC_FILE (scenarios x controllers x "
        "drawn parameters), one row each in DIR/flights.parquet, a summary per controller and "
        "figures; or re-fly one row of a campaign with full streams (replay).")
    parser.add_argument("spec", metavar="SPEC_FILE",
                        help="campaign spec (TOML, docs/campaigns.md), or the word replay")
    parser.add_argument("replay_args", nargs="*", metavar="DIR ROW",
                        help="replay only: the campaign directory and the row to re-fly")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="campaign directory to create (replay: the run directory)")
    parser.add_argument("--resume", action="store_true",
                        help="finish the campaign already in DIR: fly only the missing rows")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="fly on the Dask cluster of this scheduler (dask scheduler / "
                             "dask worker); default: an embedded cluster on this machine")
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes of the embedded cluster (default: one per core)")
    parser.add_argument("--batch", type=int, default=None,
                        help="flights per Dask task (default: about 8 tasks per worker)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def _fail(message: str, status: int = 2) -> int:
    print(f"morphquad campaign: {message}", file=sys.stderr)
    return status


def _check_numbers(args: argparse.Namespace) -> str | None:
    for name in ("workers", "batch"):
        value = getattr(args, name)
        if value is not None and not 1 <= value <= 100_000:
            return f"--{name} must be an integer in [1, 100000], got {value}"
    if args.scheduler is not None and not (args.scheduler.startswith("tcp://")
                                           and len(args.scheduler) < 300
                                           and args.scheduler.isprintable()):
        return f"--scheduler must be tcp://HOST:PORT, got {args.scheduler[:80]!r}"
    if args.scheduler is not None and args.workers is not None:
        return "--workers sizes the embedded cluster; an external one has its own workers"
    return None


def _prepare(args: argparse.Namespace, source: dict, spec: CampaignSpec) -> dict:
    """Create DIR (or, with --resume, check it is this spec's) and write campaign.json."""
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise RunDirError(f"{out} is not a directory")
    if is_campaign_dir(out):
        doc, _ = read_campaign(out)
        if not args.resume:
            raise RunDirError(f"{out} already holds a campaign: --resume finishes it, "
                              "or choose a new directory")
        if json.dumps(doc["spec"], sort_keys=True) != json.dumps(source, sort_keys=True):
            raise RunDirError(f"{out} holds a campaign of another spec; --resume needs the "
                              "spec it was started with")
        return doc
    if out.is_dir() and any(out.iterdir()):
        raise RunDirError(f"{out} is not empty and holds no campaign; choose a new directory")
    out.mkdir(parents=True, exist_ok=True)
    from gcs_scripts.flights.sim import package_version

    doc = {"kind": "campaign", "name": spec.name, "flights": spec.flights,
           "version": package_version(), "spec": source, "runs": []}
    write_json_atomic(out / CAMPAIGN_NAME, doc)
    return doc


def _campaign(args: argparse.Namespace) -> int:
    if args.out is None:
        return _fail("--out DIR is required (the campaign directory to create)")
    problem = _check_numbers(args)
    if problem:
        return _fail(problem)
    if args.replay_args:
        return _fail(f"unexpected arguments {' '.join(args.replay_args)!r} (replay is "
                     "morphquad campaign replay DIR ROW --out RUN)")
    try:
        source = load_spec(args.spec)
        spec = parse_spec(source)
        doc = _prepare(args, source, spec)
    except (SpecError, RunDirError) as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"cannot create {args.out}: {exc.strerror or exc}", 1)
    from gcs_scripts.campaign.runner import Progress, dask_client, fly_rows
    from gcs_scripts.campaign.store import FlightStore, table_schema

    store = FlightStore(args.out, table_schema(spec))
    done = store.done_rows()
    todo = [r for r in range(spec.flights) if r not in done]
    print(f"campaign {spec.name}: {spec.flights} flights ({spec.samples} samples x "
          f"{len(spec.scenarios)} scenarios x {len(spec.cases)} controllers), "
          f"{len(done)} already flown, {len(todo)} to fly -> {args.out}", file=sys.stderr)
    progress = Progress(spec.flights, len(done), enabled=not args.quiet)
    started = time.perf_counter()
    try:
        with dask_client(args.scheduler, args.workers) as client:
            outcome = fly_rows(spec, store, todo, client, args.batch, progress.update)
    except OSError as exc:  # the scheduler cannot be reached
        progress.close()
        return _fail(f"cannot reach the Dask scheduler {args.scheduler}: {exc}", 1)
    progress.close()
    table_path = store.finish()
    wall = time.perf_counter() - started
    doc["runs"].append({"flown": outcome.flown, "failed": outcome.failed,
                        "workers": outcome.workers, "batch": outcome.batch,
                        "scheduler": args.scheduler or "embedded LocalCluster",
                        "fly_s": round(outcome.wall_s, 3), "wall_s": round(wall, 3)})
    write_json_atomic(args.out / CAMPAIGN_NAME, doc)
    rate = outcome.flown / outcome.wall_s if outcome.wall_s > 0 else 0.0
    print(f"flew {outcome.flown} flights in {outcome.wall_s:.1f} s on {outcome.workers} "
          f"workers ({rate:.1f} flights/s, at most {outcome.batch} per task) -> {table_path}",
          file=sys.stderr)
    from gcs_scripts.campaign.report import write_summary

    print(write_summary(args.out, figures=not args.no_figures))
    return 0


def _replay(args: argparse.Namespace) -> int:
    if len(args.replay_args) != 2:
        return _fail("replay needs DIR ROW (morphquad campaign replay DIR ROW --out RUN)")
    if args.out is None:
        return _fail("replay needs --out RUN (the run directory to create)")
    directory, row_text = args.replay_args
    try:
        row = int(row_text)
    except ValueError:
        return _fail(f"ROW must be a row number, got {row_text[:80]!r}")
    from gcs_scripts.campaign.replay import replay

    try:
        text, status = replay(Path(directory), row, args.out, figures=not args.no_figures)
    except (RunDirError, ValueError) as exc:
        return _fail(str(exc), 1)
    print(text)
    return status


def run(args: argparse.Namespace) -> int:
    """Run the subcommand: 0 when done, 2 for a bad command line or spec, 1 otherwise."""
    if args.spec == REPLAY:
        return _replay(args)
    return _campaign(args)

