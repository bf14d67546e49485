"""The land detector on an estimate: the EKF's height over the ground it took off from is off by
tens of centimetres on the ground (the GNSS's vertical error), so a vehicle standing still while
its landing reference sinks below it is landed, however high the estimate says it is, and one
whose estimate sank a little below the landing reference is not "asked to climb"; in flight,
a hover, a descent and a climb stay airborne. Measured before: the realistic square's st stood
32 s on the ground undetected, dob took off again and drifted 9.7 m, PID crashed."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.io import POS, STATE_LEN, VEL
from autopilot.modes.land_detector import LAND_TIME_S, LandDetector
from autopilot.modes.navigator import FlightState

TICK_US = 10_000


def _landed_within(seconds: float, z: float, vz: float, ref_z: float, armed: bool = True) -> bool:
    """Whether the detector says landed within ``seconds`` of an estimate at height ``z`` over
    the remembered ground (0), vertical speed ``vz``, the reference at ``ref_z``."""
    flight = FlightState(landed=False, has_flown=True, ground_z=0.0)
    detector = LandDetector(flight)
    s = np.zeros(STATE_LEN)
    s[POS] = (3.0, 2.0, z)
    s[VEL] = (0.0, 0.0, vz)
    for i in range(round(seconds * 1e6 / TICK_US)):
        detector.update(i * TICK_US, s, armed, ref_z)
    return flight.landed


def test_on_the_ground_with_the_estimate_a_metre_high_and_the_reference_below_it_is_landed(
        ) -> None:
    assert _landed_within(2 * LAND_TIME_S, z=1.0, vz=0.05, ref_z=0.6)
    assert not _landed_within(LAND_TIME_S / 2, z=1.0, vz=0.05, ref_z=0.6)  # it takes its time


def test_an_estimate_sunk_a_little_below_the_landing_reference_is_landed() -> None:
    assert _landed_within(2 * LAND_TIME_S, z=-0.15, vz=0.0, ref_z=-0.05)


@pytest.mark.parametrize("z, vz, ref_z, what", [
    (1.0, 0.0, 1.0, "hovering where it is asked to"),
    (1.0, -0.5, 0.7, "descending at MPC_LAND_SPEED behind its reference"),
    (0.05, 0.0, 0.4, "asked to climb from low over the ground"),
    (1.0, 0.0, 0.9, "a little above its reference"),
])
def test_in_flight_it_stays_airborne(z: float, vz: float, ref_z: float, what: str) -> None:
    assert not _landed_within(3 * LAND_TIME_S, z=z, vz=vz, ref_z=ref_z), what


def test_disarmed_only_the_height_counts() -> None:
    assert not _landed_within(2 * LAND_TIME_S, z=1.0, vz=0.0, ref_z=0.0, armed=False)
    assert _landed_within(2 * LAND_TIME_S, z=0.05, vz=0.0, ref_z=0.5, armed=False)


def test_standing_disarmed_it_stays_landed_while_its_estimate_walks() -> None:
    """The realistic SITL's EKF height walks by +-0.5 m a minute on the ground; landed went
    off with it, and arming was refused ("not landed") until it walked back."""
    flight = FlightState(landed=True, has_flown=False, ground_z=0.0)
    detector = LandDetector(flight)
    s = np.zeros(STATE_LEN)
    for i, z in enumerate(np.linspace(0.0, 0.9, 200)):
        s[2] = z
        detector.update(i * TICK_US, s, False, 0.0)
        assert flight.landed
    assert flight.ground_z == pytest.approx(0.9)  # arming starts from the ground it stands on


# --- the on-board kernel's ground test (autopilot.onboard.begin): no tilt while grounded -------


def _grounded(z: float, ref_z: float, vz: float = -0.1, ref_vz: float = -0.5) -> bool:
    from autopilot.airframe import Airframe
    from autopilot.morphing import SV_LEN
    from autopilot.onboard import MD_LEN, OUT_LEN, begin
    from autopilot.reference import REF_LEN

    x, ref = np.zeros(STATE_LEN), np.zeros(REF_LEN)
    x[2], x[5], ref[2], ref[5] = z, vz, ref_z, ref_vz
    x[16:20] = np.pi / 4
    model = np.full(MD_LEN, np.nan)
    return bool(begin(0.001, True, x, ref, Airframe().packed(), np.zeros(SV_LEN), model,
                      np.zeros(OUT_LEN)))


def test_the_kernel_takes_a_touchdown_for_grounded() -> None:
    assert _grounded(z=0.001, ref_z=-0.2)


def test_an_estimate_sunk_below_home_under_its_reference_is_not_grounded() -> None:
    """The realistic square's dob: estimate 0.3 m below home, the landing reference 0.15 m
    above it, the vehicle truly 0.4 m up; grounded, it flew level and drifted 7 m."""
    assert not _grounded(z=-0.3, ref_z=-0.15)
    assert _grounded(z=-0.3, ref_z=-0.5)  # asked to be lower still: standing
