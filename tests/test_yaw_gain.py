"""Table 4's kappa_psi = 8000 at the 1 ms step: what the README says it does (it flies the
square only because the mixer's yaw limit clips U4 on most ticks)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from autopilot.allocation import SAT_YAW
from autopilot.wire import RECORDS
from sitl.offline import run_offline
from sitl.scenarios import scenario


def test_kappa_psi_8000_completes_the_square_with_the_yaw_saturated_on_most_ticks() -> None:
    """|1 - h kappa_psi| = 7 > 1: unsaturated, the yaw loop would diverge; with the mixer's yaw
    priority it completes the square, U4 clipped on over 85 % of the ticks (91.6 % measured),
    and its yaw error stays within 1e-3 rad."""
    streams: dict[str, bytearray] = defaultdict(bytearray)
    result = run_offline(scenario("square"), "st", params={"CTL_KAP_YAW": 8000.0},
                         sink=lambda topic, data: streams[topic].extend(data))
    assert not result.crashed and result.ticks == 60_000
    control = np.frombuffer(streams["control"], RECORDS["control"])
    assert np.mean((control["saturation"] & SAT_YAW) != 0) > 0.85
    state = np.frombuffer(streams["state"], RECORDS["state"])
    reference = np.frombuffer(streams["reference"], RECORDS["reference"])
    _, i, j = np.intersect1d(state["t_us"], reference["t_us"], return_indices=True)
    e_yaw = (state["euler"][i, 2] - reference["yaw"][j] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(e_yaw).max() < 1e-3
