"""``morphquad fly``: the paper's square and circle flown over MAVLink, captured and reported.

    morphquad fly square --spawn --speed 20 --out DIR     start a SITL, fly, stop it
    morphquad fly circle --out DIR                        a vehicle already running (QGC's port)
    morphquad fly square --spawn --offboard --out DIR     stream setpoints instead of a mission
    morphquad fly compare --spawn --out DIR               every controller on both, Tables 5, 6,
                                                          then the realistic world's tables
    morphquad fly compare --spawn --world paper ...       the paper world's only

The ground-station way: wait until the vehicle is ready, upload the scenario as a mission
(with the fold command at the square's corners), switch to Mission, arm, follow the progress,
wait for the landing and the disarm. While it flies, the capture records the tlog and the Zenoh
streams into DIR; then the report writes the metrics and figures, as ``morphquad sim`` does.
A flight that crashes ends there: its report covers it up to the crash and says when (after
arming) and why.

``compare`` flies as ``sim compare`` does: the paper world with the paper's gains into DIR, the
realistic world with the robust gains into DIR/realistic, each flight beside its offline run,
and prints the realistic tables after the paper's (``--world`` flies one world, ``--gains`` one
preset in both); a crash is a row saying when and why.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from autopilot.controllers import GAIN_PRESETS, controller_names, describe, gain_preset
from autopilot.frames import TangentPlane, enu_to_ned, yaw_enu_to_ned
from autopilot.reference import REF_LEN
from autopilot.wire import (
    CONFIG_BY_ID,
    CONFIG_BY_NAME,
    EVENT_ARMING,
    EVENT_LANDED,
    EVENT_MISSION_ITEM,
    GCS_REMOTE_PORT,
    PX4_AUTO_LAND,
    PX4_MAIN_AUTO,
)
from gcs_scripts.fleet.spawn import Sitl, SitlStartError, spawn_sitl
from gcs_scripts.flights.missions import Mission, mission_for
from gcs_scripts.link.vehicle_link import FlightError, M, VehicleLink
from gcs_scripts.link.zenoh_config import ClientOptions
from gcs_scripts.report import tables
from gcs_scripts.report.metrics import flight_outcome
from gcs_scripts.report.report import write_report
from gcs_scripts.runs.capture import Capture, CaptureError
from gcs_scripts.runs.rundir import RunDirError, open_run, write_json_atomic
from sitl.scenarios import SCENARIOS, Scenario, Segment, WaypointScenario, scenario
from sitl.worlds import BOTH, PAPER, REALISTIC, WORLDS

COMPARE = "compare"
#: Offboard setpoints go out every this much simulation time (MAVSDK streams at 20 Hz).
SETPOINT_PERIOD_S = 0.05
#: Wall-clock allowance beyond the scenario's own length for the vehicle to get through it.
SLACK_S = 60.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", choices=[*SCENARIOS, COMPARE])
    parser.add_argument("--connect", default=f"udpin:127.0.0.1:{GCS_REMOTE_PORT}",
                        metavar="ADDRESS",
                        help="pymavlink address of the vehicle (default %(default)s: listen "
                             "where a ground station listens)")
    parser.add_argument("--spawn", action="store_true",
                        help="start a SITL of our own for the flight and stop it afterwards")
    parser.add_argument("--speed", default="1",
                        help="with --spawn: its --speed, 1 (real time, default), N or max")
    parser.add_argument("--world", choices=[*WORLDS, BOTH], default=None,
                        help="with --spawn: its --world (sitl/worlds.py), paper (default) or "
                             "realistic, or both (compare only, its default: the realistic "
                             "tables after the paper's); compare's offline runs fly the same "
                             "world")
    parser.add_argument("--gains", choices=GAIN_PRESETS, default=None,
                        help="the controllers' gain preset, set on the vehicle as parameters "
                             "before the flight: paper (Table 4) or robust (docs/gains.md); "
                             "default: the vehicle's own (a spawned one: its --world's); compare: "
                             "paper in the paper world, robust in the realistic one")
    names = controller_names()
    parser.add_argument("--controller", choices=names, default=names[0],
                        help=f"the vehicle's controller for the flight, set as CTL_TYPE: "
                             f"{describe()} (default: %(default)s; compare flies them all)")
    parser.add_argument("--offboard", action="store_true",
                        help="stream position/velocity/acceleration setpoints in Offboard mode "
                             "instead of uploading a mission")
    parser.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT",
                        help="the vehicle's Zenoh endpoint (default: the one of its system id "
                             "on this machine)")
    parser.add_argument("--out", type=Path, required=True, help="run directory to create")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--timeout", type=float, default=30.0,
                        help="seconds to wait for the vehicle at each step (default 30)")


# --- one flight -------------------------------------------------------------------------------


class Flight:
    """One scenario flown on one vehicle, with its progress line."""

    def __init__(self, link: VehicleLink, scen: Scenario, timeout_s: float) -> None:
        self.link, self.scen, self.timeout_s = link, scen, timeout_s
        self.t_armed_s: float | None = None
        self._shown = 0.0

    def progress(self, step: str) -> None:
        """One line, rewritten: mission item, configuration, simulated time, tracking error."""
        now = time.monotonic()
        if now - self._shown < 0.5:
            return
        self._shown = now
        link = self.link
        item = getattr(link.last.get("MISSION_CURRENT"), "seq", "-")
        fold = link.last.get("NAMED_VALUE_FLOAT")
        config = CONFIG_BY_ID.get(int(fold.value)) if fold is not None else None
        pos, target = link.last.get("LOCAL_POSITION_NED"), link.last.get(
            "POSITION_TARGET_LOCAL_NED")
        error = (math.dist((pos.x, pos.y, pos.z), (target.x, target.y, target.z))
                 if pos is not None and target is not None else math.nan)
        elapsed = link.sim_time_s - self.t_armed_s if self.t_armed_s is not None else 0.0
        print(f"\r  {self.scen.name}: {step:<9} item {item:>2}  "
              f"arms {config.name if config else 'moving':<6} t {elapsed:6.1f} s  "
              f"error {error * 100:5.1f} cm ", end="", file=sys.stderr, flush=True)

    def armed_now(self) -> None:
        self.link.arm()
        self.t_armed_s = self.link.sim_time_s

    def wait_landed(self) -> None:
        """Until the vehicle has landed and disarmed itself (PX4's auto-disarm)."""
        budget = self.scen.duration_s * 2.0 + SLACK_S
        link = self.link
        while True:
            msg = link.recv(0.2)
            self.progress("flying")
            if link.sim_time_s - (self.t_armed_s or 0.0) > budget:
                raise FlightError(f"waiting for the landing: none within {budget:.0f} s of "
                                  "simulated flight")
            if (msg is not None and msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1
                    and not msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED):
                return

    def fly_mission(self, mission: Mission, home: tuple[float, float, float]) -> None:
        plane = TangentPlane(*home)
        items = []
        for it in mission.items:
            x = y = 0
            if not math.isnan(it.x):
                lat, lon, _ = plane.to_global(it.x, it.y, 0.0)
                x, y = round(lat * 1e7), round(lon * 1e7)
            items.append((it.command, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, it.params, x, y, it.z))
        self.link.upload_mission(items, self.timeout_s)
        self.link.start_mission()
        self.armed_now()
        self.wait_landed()

    def fly_offboard(self) -> None:
        """Stream the scenario's reference as setpoints in simulation time, fold on schedule,
        then land. The circle is joined from the ground by a 10 s climb to its start."""
        link, scen = self.link, self.scen
        lead_s = 0.0
        if scen.initial.position[2] > 0.0:
            lead_s = 10.0
            path = WaypointScenario("lead-in", (0.0, 0.0, 0.0),
                                    (Segment(scen.initial.position, lead_s, "X"),))
        buf = np.zeros(REF_LEN)

        def setpoint(t: float) -> None:
            if t < lead_s:
                path.reference(t, buf)
            else:
                scen.reference(t - lead_s, buf)
            link.send_position_target(enu_to_ned(buf[0:3]), enu_to_ned(buf[3:6]),
                                      enu_to_ned(buf[6:9]), yaw_enu_to_ned(buf[9]))

        folds = [(lead_s + t, CONFIG_BY_NAME[c].id) for t, c in scen.fold_schedule]
        t_sent = -1.0
        start = link.sim_time_s
        while link.sim_time_s - start < 1.0:  # PX4 wants setpoints before Offboard
            link.recv(0.05)
            setpoint(0.0)
        link.start_offboard()
        self.armed_now()
        end = lead_s + scen.duration_s
        while (t := link.sim_time_s - self.t_armed_s) < end:
            link.recv(0.02)
            if t - t_sent >= SETPOINT_PERIOD_S:
                setpoint(t + SETPOINT_PERIOD_S)  # where it should be at the next one
                t_sent = t
            while folds and t >= folds[0][0]:
                link.fold(folds.pop(0)[1])
            self.progress("offboard")
        link.set_mode(PX4_MAIN_AUTO, PX4_AUTO_LAND)
        self.wait_landed()


def _window_us(out: Path, mission: Mission | None, lead_s: float, duration_s: float) -> list:
    """The scenario's part of the capture, from its event stream (exact simulation times);
    a flight that crashed: from the arming to the crash."""
    run = open_run(out, require=())
    events = run.stream("event")
    arming = events[events["kind"] == EVENT_ARMING]
    armed = arming[arming["value"] == 1.0]
    if armed.size == 0:
        raise FlightError("the capture holds no arming event")
    t_arm = int(armed["t_us"][0])
    crash = flight_outcome(run)
    if crash["crashed"]:
        return [t_arm, max(t_arm + 1, round(crash["crash_time_s"] * 1e6))]
    if mission is None:  # offboard: the scenario's reference ran from t_arm + lead
        start = t_arm + round(lead_s * 1e6)
        return [start, start + round(duration_s * 1e6)]
    reached = events[events["kind"] == EVENT_MISSION_ITEM]
    times = {int(v): int(t) for t, v in zip(reached["t_us"], reached["value"], strict=True)}
    first, last = mission.window
    landed = events[(events["kind"] == EVENT_LANDED) & (events["t_us"] > t_arm)]
    if last not in times and mission.items[last].z <= 0.0 and landed.size:
        # A leg that ends on the ground ends with the touchdown: a controller that sways more
        # than the acceptance radius lands (and disarms) before "reaching" the waypoint.
        times[last] = int(landed["t_us"][0])
    for item in (first, last):
        if item is not None and item not in times:
            raise FlightError(f"the capture lacks the completion of mission item {item}")
    return [t_arm if first is None else times[first], times[last]]


def crash_after_arming(metrics: Mapping, window_us: Sequence[int]) -> str:
    """When and why a flight crashed, its time from the arming (the window's start: the
    scenario's time, as an offline run's is from its start)."""
    after_s = metrics["crash_time_s"] - window_us[0] / 1e6
    return f"at {after_s:.1f} s: {metrics['crash_reason']}"


def fly_one(args: argparse.Namespace, scenario_name: str, controller: str, out: Path,
            world: str = PAPER, gains: str | None = None) -> dict:
    """Fly one scenario (``world``: a spawned vehicle's; ``gains``: the preset to set, None
    for the vehicle's own); returns its metrics, ``tables.CRASH_KEY`` saying when after
    arming and why if it crashed. Raises FlightError/CaptureError naming the step."""
    scen = scenario(scenario_name)
    sitl: Sitl | None = (spawn_sitl(args.speed, extra=["--world", world]) if args.spawn
                         else None)
    # where the vehicle sends its ground-station telemetry: we listen there
    address = f"udpin:127.0.0.1:{sitl.remote('gcs')[1]}" if sitl else args.connect
    link = VehicleLink(address)
    capture: Capture | None = None
    try:
        print(f"{scen.name}/{controller}: connecting to {address} ...", file=sys.stderr)
        link.connect(args.timeout)
        home = link.wait_ready(args.timeout)
        link.set_param("CTL_TYPE", controller_names().index(controller), integer=True)
        for name, value in (gain_preset(gains) if gains else {}).items():
            link.set_param(name, value)
        mission = None if args.offboard else mission_for(scen)
        for name, value in (mission.params if mission else {}).items():
            link.set_param(name, value)
        zenoh = (ClientOptions(connect=tuple(args.zenoh_connect)) if args.zenoh_connect else
                 ClientOptions(connect=tuple(sitl.zenoh_endpoints)) if sitl else
                 ClientOptions.for_sysid(link.sysid))
        capture = Capture(out, sysid=link.sysid, zenoh_options=zenoh,
                          mavlink_connection=link.conn, schema_timeout_s=args.timeout,
                          manifest={"kind": "sitl-flight", "scenario": scen.name,
                                    "controller": controller, "speed": args.speed,
                                    "world": world if sitl else None, "gains": gains,
                                    "way": "offboard" if args.offboard else "mission"})
        capture.start()
        flight = Flight(link, scen, args.timeout)
        if mission is None:
            flight.fly_offboard()
        else:
            flight.fly_mission(mission, home)
        print(file=sys.stderr)
        time.sleep(0.2)  # the last samples in flight on the bus
        if sitl is not None:  # ours: it goes first, so that no sample is left in flight
            sitl.stop(signal.SIGINT)
        manifest = capture.stop("landed")
        capture = None
        lead_s = 10.0 if args.offboard and scen.initial.position[2] > 0 else 0.0
        manifest["window_us"] = _window_us(out, mission, lead_s, scen.duration_s)
        write_json_atomic(out / "manifest.json", manifest)
        metrics = write_report(out, figures=not args.no_figures)
        if metrics["crashed"]:
            metrics[tables.CRASH_KEY] = crash_after_arming(metrics, manifest["window_us"])
        return metrics
    finally:
        if capture is not None:
            capture.stop("aborted")
        link.close()
        if sitl is not None:
            sitl.stop(signal.SIGINT)


def _line(scen: str, controller: str, metrics: dict, out: Path) -> str:
    crash = tables.crash_text(metrics)
    return (f"{scen}/{controller}: MSE_position {metrics['mse_position']:.3g}, MSE_attitude "
            f"{metrics['mse_attitude']:.3g}, MSI {metrics['msi']:.2f}"
            f"{f' [CRASHED {crash}]' if crash else ''} -> {out}")


def _compare(args: argparse.Namespace, worlds: tuple[str, ...]) -> int:
    """Every controller on both scenarios in each of ``worlds``, each flight beside its
    offline run: the first world's in ``args.out``, the others' in ``args.out/<world>``; the
    tables of each world, one after the other. 1 if a flight of the paper world crashed."""
    from gcs_scripts.flights.sim import fly_to_directory, table_metrics
    from sitl.config import load_config

    if not args.spawn:
        print("morphquad fly compare: needs --spawn (one fresh vehicle per flight)",
              file=sys.stderr)
        return 2
    done, failed = [], False
    for i, world in enumerate(worlds):
        home = args.out if i == 0 else args.out / world
        config = load_config(None, world)  # its preset's gains (docs/gains.md) ...
        if args.gains is not None:  # ... unless asked for others
            config = replace(config, gains=args.gains)
        flights: dict[str, dict[str, dict]] = {}
        offline: dict[str, dict[str, dict]] = {}
        for scen in SCENARIOS:
            for ctl in controller_names():
                out = home / f"{scen}-{ctl}"
                flights.setdefault(scen, {})[ctl] = metrics = fly_one(args, scen, ctl, out,
                                                                      world, args.gains)
                print(_line(scen, ctl, metrics, out), file=sys.stderr)
                result, offline_metrics = fly_to_directory(
                    scen, ctl, home / "offline" / f"{scen}-{ctl}", config, {}, figures=False)
                offline.setdefault(scen, {})[ctl] = table_metrics(result, offline_metrics)
                failed |= world == PAPER and (bool(metrics["crashed"]) or result.crashed)
        done.append((world, config.gains, {"SITL flight": flights, "offline": offline}))
    print(tables.write_comparisons(args.out, done))
    return 1 if failed else 0


def run(args: argparse.Namespace) -> int:
    if args.world == BOTH and args.scenario != COMPARE:
        print("morphquad fly: --world both flies compare only (one flight flies one world)",
              file=sys.stderr)
        return 2
    if args.world not in (None, PAPER) and not args.spawn:
        print("morphquad fly: --world needs --spawn (a running vehicle flies its own world)",
              file=sys.stderr)
        return 2
    if not 0 < args.timeout < math.inf:
        print(f"morphquad fly: --timeout must be a number of seconds > 0, got {args.timeout}",
              file=sys.stderr)
        return 2
    try:
        if args.scenario == COMPARE:
            world = args.world or BOTH
            return _compare(args, (PAPER, REALISTIC) if world == BOTH else (world,))
        metrics = fly_one(args, args.scenario, args.controller, args.out,
                          args.world or PAPER, args.gains)
    except (FlightError, CaptureError, RunDirError, SitlStartError) as exc:
        print(f"\nmorphquad fly: {exc}", file=sys.stderr)
        return 1
    print(_line(args.scenario, args.controller, metrics, args.out))
    return 1 if metrics["crashed"] else 0
