"""``morphquad estimator``: the on-board EKF against the truth, offline, on the realistic sensors.

    morphquad estimator rest                 on the ground, disarmed (GNSS + baro + mag)
    morphquad estimator square --aiding vision   the square flown on the motion-capture EKF
    morphquad estimator rest --seeds 10      the same on seeds 0..9: the spread over the draws

The vehicle stands on the ground, disarmed, for ``--preroll`` seconds (the filter starts and
converges: the time the pre-arm check first passes is reported), then flies (``square``, the
schedule shifted by the pre-roll) or keeps standing (``rest``). Every tick after the pre-roll,
the estimate the controllers fly on is compared with the plant's state: RMS errors of position,
velocity and attitude, the normalised estimation error squared (NEES, per dimension: about 1
for a consistent filter, below 1 for a cautious one) and the innovation test ratios of the
fusions (above 1: rejected). ``--seeds N`` repeats the check on N consecutive seeds (new noise
and bias draws of every sensor) and prints each seed's line and the median and the maximum over
them: one seed's numbers are one draw of the sensors' errors.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from autopilot.controllers import controller_names
from autopilot.estimation.ekf import R_LEN, R_MAG, R_POS_H, R_POS_V, R_VEL
from autopilot.frames import rot_zyx
from autopilot.params import parse_assignment
from autopilot.vehicle import onboard_specs
from sitl.config import SimConfig, load_config
from sitl.offline import FoldSchedule
from sitl.scenarios import SQUARE

#: Aiding -> (the sensor models turned on, the on-board parameters that select the fusion).
AIDING: dict[str, tuple[tuple[str, ...], dict[str, float]]] = {
    "gnss": (("imu", "baro", "mag", "gps", "arms"), {}),
    "vision": (("imu", "vision", "arms"),
               {"EKF2_EV_CTRL": 11, "EKF2_GPS_CTRL": 0, "EKF2_BARO_CTRL": 0,
                "EKF2_MAG_TYPE": 5}),
}
#: Flights: standing on the square's start, or the square (it starts on the ground).
FLIGHTS = ("rest", "square")
RATIO_NAMES = {R_VEL: "velocity", R_POS_H: "horizontal position", R_POS_V: "height",
               R_MAG: "heading"}


@dataclass
class EstimatorCheck:
    flight: str
    controller: str
    aiding: str
    seconds: float  #: compared after the pre-roll [s]
    converged_s: float | None  #: when the pre-arm check first passed [s], None: never
    rms: np.ndarray = field(default_factory=lambda: np.zeros(9))  #: pos, vel, attitude (rad)
    nees: np.ndarray = field(default_factory=lambda: np.zeros(3))  #: per dimension
    ratio_mean: np.ndarray = field(default_factory=lambda: np.zeros(R_LEN))
    ratio_max: np.ndarray = field(default_factory=lambda: np.zeros(R_LEN))
    rejected: np.ndarray = field(default_factory=lambda: np.zeros(R_LEN))  #: share > 1
    crashed: bool = False
    crash_reason: str = ""


def realistic_config(config: SimConfig, aiding: str) -> SimConfig:
    """``config`` with the sensor models of ``aiding`` on."""
    s = config.sensors
    return replace(config, sensors=replace(
        s, **{n: replace(getattr(s, n), enabled=True) for n in AIDING[aiding][0]}))


def attitude_error(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Body-frame rotation vector from the estimated ZYX attitude to the true one [rad]."""
    d = rot_zyx(*est).T @ rot_zyx(*truth)
    angle = math.acos(max(-1.0, min(1.0, (float(np.trace(d)) - 1.0) / 2.0)))
    axis = np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])
    n = float(np.linalg.norm(axis))
    return axis * (angle / n) if n > 1e-12 else 0.5 * axis


class _ShiftedSquare:
    """The square's reference, ``offset_us`` later (the pre-roll stands at its start)."""

    def __init__(self, offset_us: int) -> None:
        self.offset_us = offset_us

    def update(self, t_us: int, state: np.ndarray, ref: np.ndarray) -> None:
        SQUARE.reference(max(t_us - self.offset_us, 0) * 1e-6, ref)


def check_estimator(flight: str, controller: str, aiding: str, config: SimConfig,
                    params: dict[str, float] | None = None, preroll_s: float = 10.0,
                    rest_s: float = 30.0) -> EstimatorCheck:
    """Fly ``flight`` on the EKF with ``aiding``'s sensors; its errors against the truth."""
    from sitl.build import scenario_vehicle

    vehicle = scenario_vehicle(SQUARE, controller, realistic_config(config, aiding),
                               {**AIDING[aiding][1], **(params or {})}, estimator="ekf")
    loop, ap, plant = vehicle.loop, vehicle.autopilot, vehicle.plant
    ekf = ap.ekf
    ap.disarm()
    preroll_us = round(preroll_s * 1e6)
    converged = None
    while loop.t_us < preroll_us:
        loop.tick()
        if converged is None and ekf.prearm_problem() is None:
            converged = loop.t_us * 1e-6
    seconds = rest_s if flight == "rest" else SQUARE.duration_s
    if flight == "square":
        ap.guidance = _ShiftedSquare(preroll_us)
        schedule = FoldSchedule(SQUARE, ap)
        schedule.pending = [(t + preroll_us, c) for t, c in schedule.pending]
        loop.attachments.append(schedule)
        ap.arm(reason="estimator check")
    errors, nees, ratios = [], [], []
    aided = (ap.sensors.gps, ap.sensors.vision)
    last = [r.t_us for r in aided]
    end_us = preroll_us + round(seconds * 1e6)
    truth, est = plant.state, ap.state
    while loop.t_us < end_us and not plant.crashed:
        loop.tick()
        err = np.concatenate([est[0:3] - truth[0:3], est[3:6] - truth[3:6],
                              attitude_error(est[6:9], truth[6:9])])
        errors.append(err)
        if ekf.initialised:  # before, there is no covariance to judge the errors by
            cov = ekf.P
            nees.append([err[b] @ np.linalg.solve(cov[b, b], err[b]) / 3.0
                         for b in (slice(0, 3), slice(3, 6), slice(6, 9))])
        now = [r.t_us for r in aided]
        if now != last:
            last = now
            ratios.append(ekf.ratios.copy())
    e = np.array(errors)
    r = np.array(ratios) if ratios else np.zeros((1, R_LEN))
    return EstimatorCheck(
        flight=flight, controller=controller, aiding=aiding,
        seconds=loop.t_us * 1e-6 - preroll_s,
        converged_s=converged, rms=np.sqrt((e ** 2).mean(axis=0)),
        nees=np.mean(nees, axis=0) if nees else np.full(3, np.nan),
        ratio_mean=r.mean(axis=0), ratio_max=r.max(axis=0), rejected=(r > 1.0).mean(axis=0),
        crashed=plant.crashed, crash_reason=plant.crash_reason)


def format_check(c: EstimatorCheck) -> str:
    """The check as a small table."""
    what = "standing on the ground" if c.flight == "rest" else f"the square flown by {c.controller}"
    conv = "never" if c.converged_s is None else f"after {c.converged_s:.2f} s"
    lines = [f"EKF on the realistic {c.aiding} sensors, {what}, {c.seconds:.0f} s compared",
             f"converged (pre-arm check passed) {conv} on the ground"]
    if c.crashed:
        lines.append(f"CRASHED: {c.crash_reason}")
    rms, deg = c.rms, np.degrees(c.rms[6:9])
    lines += [
        f"{'':16}{'RMS error x/roll, y/pitch, z/yaw':>36}  NEES/dim",
        f"{'position':16}{rms[0]:12.3f}{rms[1]:12.3f}{rms[2]:12.3f} m     {c.nees[0]:6.2f}",
        f"{'velocity':16}{rms[3]:12.3f}{rms[4]:12.3f}{rms[5]:12.3f} m/s   {c.nees[1]:6.2f}",
        f"{'attitude':16}{deg[0]:12.3f}{deg[1]:12.3f}{deg[2]:12.3f} deg   {c.nees[2]:6.2f}",
        "innovation test ratios (above 1: rejected): mean / max / rejected share",
    ]
    for i, name in RATIO_NAMES.items():
        if c.ratio_max[i] > 0.0:
            lines.append(f"  {name:22}{c.ratio_mean[i]:8.3f}{c.ratio_max[i]:8.3f}"
                         f"{c.rejected[i]:8.1%}")
    return "\n".join(lines)


def format_seed_line(seed: int, c: EstimatorCheck) -> str:
    """One seed's check in one line: RMS errors, NEES, convergence, rejections."""
    conv = "never" if c.converged_s is None else f"{c.converged_s:.2f} s"
    crash = f"  CRASHED: {c.crash_reason}" if c.crashed else ""
    return (f"seed {seed:3d}  pos {_triple(c.rms[0:3], 3)} m  vel {_triple(c.rms[3:6], 3)} m/s  "
            f"att {_triple(np.degrees(c.rms[6:9]), 2)} deg  NEES {_triple(c.nees, 2)}  "
            f"converged {conv}  rejected {c.rejected.max():.1%}{crash}")


def _triple(v: np.ndarray, digits: int) -> str:
    return ", ".join(f"{x:.{digits}f}" for x in v)


def format_spread(seeds: list[int], checks: list[EstimatorCheck]) -> str:
    """Median and maximum over the seeds' checks of the RMS errors and the NEES."""
    rms = np.array([c.rms for c in checks])
    nees = np.array([c.nees for c in checks])
    conv = [c.converged_s for c in checks if c.converged_s is not None]
    c = checks[0]
    what = "standing on the ground" if c.flight == "rest" else f"the square flown by {c.controller}"
    lines = [f"over {len(checks)} seeds ({seeds[0]}..{seeds[-1]}), {c.aiding} aiding, {what}:",
             f"{'':16}{'median x/roll, y/pitch, z/yaw':>36}{'max x/roll, y/pitch, z/yaw':>36}"]
    for name, sl, unit, scale in (("RMS position", slice(0, 3), "m", 1.0),
                                  ("RMS velocity", slice(3, 6), "m/s", 1.0),
                                  ("RMS attitude", slice(6, 9), "deg", math.degrees(1.0))):
        med, top = np.median(rms[:, sl], axis=0) * scale, rms[:, sl].max(axis=0) * scale
        lines.append(f"{name:16}" + "".join(f"{x:12.3f}" for x in (*med, *top)) + f" {unit}")
    lines.append(f"{'NEES pos/vel/att':16}" + "".join(
        f"{x:12.2f}" for x in (*np.median(nees, axis=0), *nees.max(axis=0))))
    lines.append(f"converged in {len(conv)} of {len(checks)}"
                 + (f", after {min(conv):.2f}..{max(conv):.2f} s" if conv else "")
                 + f"; crashed {sum(c.crashed for c in checks)}; largest rejected share "
                 f"{max(float(c.rejected.max()) for c in checks):.1%}")
    return "\n".join(lines)


def _param_assignment(text: str) -> tuple[str, float]:
    try:
        return parse_assignment(text, onboard_specs())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and 0.0 < value <= 3600.0):
        raise argparse.ArgumentTypeError(f"{text} is not a duration in (0, 3600] s")
    return value


def _seed_count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 1 <= value <= 1000:
        raise argparse.ArgumentTypeError(f"{value} seeds: give 1 to 1000")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("flight", choices=FLIGHTS,
                        help="rest: standing on the ground; square: the paper's scenario 1")
    names = controller_names()
    parser.add_argument("--controller", choices=names, default=names[0],
                        help="controller flying the square (default: %(default)s)")
    parser.add_argument("--aiding", choices=list(AIDING), default="gnss",
                        help="gnss: GNSS + barometer + magnetometer; vision: motion capture "
                             "position and yaw (default: %(default)s)")
    parser.add_argument("--params", type=Path, default=None, metavar="FILE",
                        help="TOML file overriding the simulated world (the aiding's sensor "
                             "models are turned on in it)")
    parser.add_argument("--set", type=_param_assignment, action="append", default=[],
                        metavar="NAME=VALUE", help="on-board parameter, e.g. EKF2_BARO_NOISE=1")
    parser.add_argument("--seed", type=int, default=None,
                        help="world seed: sensor noise draws (default: the parameter file's, 0)")
    parser.add_argument("--seeds", type=_seed_count, default=1, metavar="N",
                        help="run on N consecutive seeds from --seed and print the median and "
                             "maximum over them (default: %(default)s)")
    parser.add_argument("--preroll", type=_positive, default=10.0, metavar="S",
                        help="seconds on the ground before the comparison (default: %(default)s)")
    parser.add_argument("--duration", type=_positive, default=30.0, metavar="S",
                        help="seconds compared at rest (default: %(default)s)")


def _world(args: argparse.Namespace) -> SimConfig:
    """The world of ``--params`` and ``--seed``; ValueError with the reason."""
    if args.seed is not None and args.seed < 0:
        raise ValueError("--seed must be >= 0")
    config = load_config(args.params)
    return config if args.seed is None else replace(config, seed=args.seed)


def run(args: argparse.Namespace) -> int:
    try:  # a refused world or parameter: one line
        world = _world(args)
        checks = []
        for seed in range(world.seed, world.seed + args.seeds):
            checks.append(check_estimator(args.flight, args.controller, args.aiding,
                                          replace(world, seed=seed), dict(args.set),
                                          args.preroll, args.duration))
            if args.seeds > 1:
                print(format_seed_line(seed, checks[-1]), flush=True)
    except ValueError as exc:
        print(f"morphquad estimator: {exc}", file=sys.stderr)
        return 2
    if args.seeds > 1:
        print(format_spread(list(range(world.seed, world.seed + args.seeds)), checks))
    else:
        print(format_check(checks[0]))
    return 1 if any(c.crashed or c.converged_s is None for c in checks) else 0
