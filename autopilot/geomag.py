"""Earth's main magnetic field from the World Magnetic Model (WMM2025, through pygeomag): the
vehicle's declination look-up, as PX4 carries one (its ``geo_lookup`` tables, built from the
WMM of its release), and the simulated world's field (``sitl.sensors.mag``), one model for both.
"""

from __future__ import annotations

import math

import numpy as np

NT_TO_GAUSS = 1e-5
#: The date the on-board look-up stands for [decimal year]: fixed, as a firmware's tables are
#: (the declination near the default home moves about 0.13 deg a year).
ONBOARD_YEAR = 2026.0


def wmm_field_ned(lat_deg: float, lon_deg: float, alt_m: float, year: float) -> np.ndarray:
    """Earth's main field [gauss], NED, at a place and date (WMM2025, pygeomag)."""
    from pygeomag import GeoMag  # imported only when the field is asked for

    r = GeoMag(coefficients_file="wmm/WMM_2025.COF").calculate(
        glat=lat_deg, glon=lon_deg, alt=alt_m * 1e-3, time=year)
    return np.array([r.x, r.y, r.z]) * NT_TO_GAUSS


def declination(lat_deg: float, lon_deg: float, alt_m: float,
                year: float = ONBOARD_YEAR) -> float:
    """Magnetic declination [rad], east of true north positive, at a place and date."""
    north, east, _ = wmm_field_ned(lat_deg, lon_deg, alt_m, year)
    return math.atan2(east, north)
