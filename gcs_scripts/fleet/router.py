"""``morphquad router``: a Zenoh router, so that vehicles on several machines share one bus.

Each vehicle joins it (``morphquad sitl --zenoh-connect tcp/ROUTER:7447``), and so do the ground
tools (``morphquad capture --zenoh-connect tcp/ROUTER:7447``); every tool then sees the keys of
every vehicle, ``morphquad/<sysid>/<topic>``. It is a Zenoh session in router mode: Eclipse's
``zenohd`` is not on PyPI, and any Zenoh router (zenohd included) serves as well.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

import zenoh

from autopilot.wire import ZENOH_PORT_BASE
from sitl.bus import BusError, session_config, zenoh_error_text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help=f"endpoint to listen on, repeatable (default "
                             f"tcp/127.0.0.1:{ZENOH_PORT_BASE}; tcp/0.0.0.0:{ZENOH_PORT_BASE} "
                             "accepts other machines)")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", default=[],
                        help="another router to join, repeatable")


def run(args: argparse.Namespace) -> int:
    listen = args.listen or [f"tcp/127.0.0.1:{ZENOH_PORT_BASE}"]
    try:
        config = session_config("router", listen, args.connect)
        zenoh.init_log_from_env_or("error")
        session = zenoh.open(config)
    except (BusError, zenoh.ZError) as exc:
        text = exc if isinstance(exc, BusError) else zenoh_error_text(exc)
        print(f"morphquad router: {text}", file=sys.stderr)
        return 1
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        print(f"morphquad router: listening on {', '.join(listen)}"
              + (f", joined {', '.join(args.connect)}" if args.connect else ""), flush=True)
        stop.wait()
    finally:
        session.close()
    print("morphquad router: stopped", flush=True)
    return 0
