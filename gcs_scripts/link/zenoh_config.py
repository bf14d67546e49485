"""Zenoh session options of the ground tools (capture, examples, mission scripts).

A tool joins the vehicle's bus: by default it connects, as a peer, to the endpoint the vehicle
of that system id listens on (tcp/127.0.0.1:7447 + sysid - 1), with scouting off so that it
talks to nothing else. ``--zenoh-connect`` points it at another vehicle, a router or another
machine; ``--zenoh-mode client`` joins a router. The config itself is built by
``sitl.bus.session_config``, so both sides of the bus use one definition.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import zenoh

from autopilot.wire import ZENOH_PORT_BASE, instance_of_sysid
from sitl.bus import BusError, default_endpoint, session_config, zenoh_error_text

CLIENT_MODES = ("peer", "client")


@dataclass(frozen=True)
class ClientOptions:
    """How a ground tool joins the bus."""

    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()

    @classmethod
    def for_sysid(cls, sysid: int) -> ClientOptions:
        """Connect to the default endpoint of vehicle ``sysid`` on this machine."""
        return cls(connect=(default_endpoint(instance_of_sysid(sysid)),))

    def config(self) -> zenoh.Config:
        return session_config(self.mode, self.listen, self.connect)

    def describe(self) -> dict:
        """For manifests and messages."""
        return {"mode": self.mode, "connect": list(self.connect), "listen": list(self.listen)}


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """``--zenoh-connect``, ``--zenoh-listen``, ``--zenoh-mode`` of a ground tool."""
    g = parser.add_argument_group("Zenoh")
    g.add_argument(
        "--zenoh-connect",
        action="append",
        metavar="ENDPOINT",
        help="endpoint of the vehicle (or router) to join, repeatable "
        f"(default tcp/127.0.0.1:{ZENOH_PORT_BASE}+sysid-1, the vehicle's default)",
    )
    g.add_argument(
        "--zenoh-listen",
        action="append",
        metavar="ENDPOINT",
        help="endpoint to listen on as well, repeatable (default none)",
    )
    g.add_argument(
        "--zenoh-mode",
        choices=CLIENT_MODES,
        default="peer",
        help="peer (default) or client of a router",
    )


def options_from_args(args: argparse.Namespace, sysid: int) -> ClientOptions:
    """The options parsed by ``add_zenoh_arguments`` for vehicle ``sysid``."""
    connect = tuple(getattr(args, "zenoh_connect", None) or ())
    listen = tuple(getattr(args, "zenoh_listen", None) or ())
    mode = getattr(args, "zenoh_mode", "peer") or "peer"
    if mode == "client" and listen:
        raise BusError("--zenoh-listen does not apply to --zenoh-mode client")
    if not connect and not listen:
        connect = ClientOptions.for_sysid(sysid).connect
    return ClientOptions(mode=mode, connect=connect, listen=listen)


def open_session(options: ClientOptions, timeout_s: float = 10.0) -> zenoh.Session:
    """Open a session; in client mode retry until the router answers or ``timeout_s`` passes
    (a client's open fails at once when the router is not up yet; a peer's does not)."""
    zenoh.init_log_from_env_or("error")
    config = options.config()
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            if options.mode != "client" or time.monotonic() >= deadline:
                raise BusError(
                    f"cannot open a Zenoh session ({options.mode}, "
                    f"connect {', '.join(options.connect) or '-'}): {zenoh_error_text(exc)}"
                ) from None
        time.sleep(0.2)
        config = options.config()  # a Config is consumed by open()
