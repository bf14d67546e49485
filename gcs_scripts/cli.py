"""The ``morphquad`` command: the user's front door.

Each subcommand lives in its own module, which provides ``add_arguments(parser)`` and
``run(args) -> int``; only the chosen one is imported, so ``morphquad --help`` is instant.
``sitl`` and ``sim`` hand over to the ``sitl`` package; the rest are ground tools.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from types import ModuleType
from typing import NoReturn

#: name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("gcs_scripts.flights.sim",
            "fly a paper scenario offline, unpaced, into a run directory"),
    "estimator": ("gcs_scripts.flights.estimator",
                  "the on-board EKF against the truth on the realistic sensors, offline"),
    "sitl": ("sitl.process",
             "run the vehicle: 1 kHz plant + autopilot, MAVLink over UDP, Zenoh"),
    "report": ("gcs_scripts.report.report",
               "metrics (eq. 84) and paper-style figures of a run directory"),
    "export": ("gcs_scripts.analysis.export",
               "a run directory's topics as Parquet or CSV tables (pandas)"),
    "view": ("gcs_scripts.analysis.rerun_view",
             "live 3-D view of the vehicles on the Zenoh bus, in Rerun's viewer"),
    "capture": ("gcs_scripts.runs.capture",
                "record MAVLink (tlog) and the Zenoh streams of a vehicle"),
    "fly": ("gcs_scripts.flights.fly",
            "fly the paper's square or circle over MAVLink and report it"),
    "campaign": ("gcs_scripts.campaign.cli",
                 "Monte Carlo campaign of offline flights on Dask, one Parquet row each"),
    "bench": ("gcs_scripts.bench.bench",
              "step cost, real-time factor, pacing lag and bus figures"),
    "router": ("gcs_scripts.fleet.router",
               "a Zenoh router: vehicles on several machines, one bus"),
    "qgc-actions": ("gcs_scripts.flights.qgc_actions",
                    "QGroundControl buttons for the six configurations"),
    "swarm": ("gcs_scripts.fleet.swarm",
              "several vehicles in a formation, one ground station for all"),
}


class _Parser(argparse.ArgumentParser):
    """argparse, with a bad command line reported in one line (the usage is --help's)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def subcommand_parser(name: str) -> tuple[argparse.ArgumentParser, ModuleType]:
    """The parser of ``morphquad NAME`` and the module that runs it."""
    module_name, text = SUBCOMMANDS[name]
    module = importlib.import_module(module_name)
    parser = _Parser(prog=f"morphquad {name}", description=text)
    module.add_arguments(parser)
    return parser, module


def _top_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="morphquad",
        description="Software-in-the-loop simulator of a foldable quadrotor (X, Y, YI, H, T, O) "
        "with the backstepping + super-twisting autopilot, flown over MAVLink.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_module, text) in SUBCOMMANDS.items():
        sub.add_parser(name, help=text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    top = _top_parser()
    if not argv or argv[0] in ("-h", "--help"):
        top.print_help()
        return 0 if argv else 2
    name = argv[0]
    if name not in SUBCOMMANDS:
        top.error(f"unknown command {name!r} (choose from {', '.join(SUBCOMMANDS)})")
    parser, module = subcommand_parser(name)
    args = parser.parse_args(argv[1:])
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
