"""The standard atmosphere (ISA troposphere): static pressure at an altitude, the one law the
world's barometer and the telemetry's pressure both use."""

from __future__ import annotations

#: ISA sea-level pressure [Pa], lapse rate over sea-level temperature [1/m] (0.0065 K/m over
#: 288.15 K) and exponent g M / (R L), as PX4's barometer simulator (SensorBaroSim).
P0_PA, LAPSE_OVER_T0, EXPONENT = 101325.0, 2.25577e-5, 5.25588
T0_C, LAPSE_K_PER_M = 15.0, 0.0065  #: ISA sea-level temperature [degC] and lapse rate [K/m]


def isa_pressure(alt_m: float) -> float:
    """Static pressure [Pa] at ``alt_m`` metres above mean sea level."""
    return P0_PA * (1.0 - LAPSE_OVER_T0 * alt_m) ** EXPONENT


def isa_altitude(pressure_pa: float) -> float:
    """The altitude [m AMSL] at which the standard atmosphere has ``pressure_pa``."""
    return (1.0 - (pressure_pa / P0_PA) ** (1.0 / EXPONENT)) / LAPSE_OVER_T0


def isa_temperature(alt_m: float) -> float:
    """Air temperature [degC] at ``alt_m`` metres above mean sea level."""
    return T0_C - LAPSE_K_PER_M * alt_m
