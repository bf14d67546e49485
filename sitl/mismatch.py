"""Model mismatch: the true vehicle (the plant's) relative to the one the autopilot believes.

The shorthand ``[mismatch]`` of a --params file states relative errors of the truth against
the believed airframe; ``true_airframe`` turns them into airframe fields, and the airframe
model (``autopilot.airframe.mass_properties``) makes the CoG and the inertia of every
configuration from those, so no second formula for J(sigma) exists here.
"""

from __future__ import annotations

from dataclasses import dataclass

from autopilot.airframe import Airframe
from autopilot.ranges import Range, check_fields

MISMATCH_RANGES = {
    "mass": Range(-0.4, 1.0, "relative"),
    "inertia": Range(-0.5, 1.0, "relative"),
    "thrust": Range(-0.5, 0.5, "relative"),
    "cog": Range(-0.05, 0.05, "m"),  # per axis, a quarter of the arm
}


@dataclass(frozen=True)
class Mismatch:
    """How the truth differs from the believed airframe; all zero: the autopilot is right."""

    #: true total mass = (1 + mass) x believed; the difference is payload in the central body,
    #: so the CoG moves towards the body in the Y, YI and T configurations and J changes with it
    mass: float = 0.0
    #: true inertia about the CoG = (1 + inertia) x the model's, in every configuration
    inertia: float = 0.0
    #: true CoG - believed CoG in the body plane (x forward, y left) [m], every configuration:
    #: the central body's mass moved by this times total over body mass
    cog: tuple[float, float] = (0.0, 0.0)
    #: true thrust coefficient b = (1 + thrust) x believed (the yaw drag k_d is unchanged)
    thrust: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.cog, tuple | list) or len(self.cog) != 2:
            raise ValueError("mismatch.cog must have two components (x, y) [m]")
        check_fields("mismatch", self, MISMATCH_RANGES)

    @property
    def exact(self) -> bool:
        """No error at all: the truth is the believed airframe."""
        return self == Mismatch()

    def true_airframe(self, believed: Airframe) -> Airframe:
        """The plant's airframe for an autopilot that believes ``believed``; ValueError if the
        errors make an impossible vehicle (e.g. a central body lighter than its range)."""
        if self.exact:
            return believed
        changes: dict[str, float] = {}
        m_body = believed.m_body + self.mass * believed.mass
        mass = believed.mass + self.mass * believed.mass
        if self.mass:
            changes["m_body"] = m_body
        if any(self.cog):
            changes["body_x"] = believed.body_x + self.cog[0] * mass / m_body
            changes["body_y"] = believed.body_y + self.cog[1] * mass / m_body
        if self.inertia:
            changes["inertia_factor"] = believed.inertia_factor * (1.0 + self.inertia)
        if self.thrust:
            changes["b"] = believed.b * (1.0 + self.thrust)
        try:
            return believed.replace(**changes)
        except ValueError as exc:
            raise ValueError(f"[mismatch] makes an impossible vehicle: {exc}") from None
