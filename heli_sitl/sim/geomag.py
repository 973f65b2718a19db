"""The earth's magnetic field at a place and date: the World Magnetic Model (WMM2025).

The WMM is the standard model of the main field that navigation systems use, PX4's included (its
declination, inclination and strength tables are generated from it, and its preflight check compares
the magnetometer with them). The model is evaluated by NOAA/CIRES's own implementation
(``wmm-calculator``); it is valid from 2024-11-13 to 2030-01-01.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

import numpy as np

WMM_VALID = (dt.date(2024, 11, 13), dt.date(2030, 1, 1))  # WMM2025's validity
FLIGHT_DATE = dt.date(2026, 1, 1)  # the date the field is taken at, unless a scenario gives one


@dataclass(frozen=True)
class EarthField:
    """The main field at one place: total intensity [nT], declination (east positive) and
    inclination (down positive) [deg]."""

    field_nT: float
    declination_deg: float
    inclination_deg: float


def wmm_field(lat_deg: float, lon_deg: float, alt_m: float, date: dt.date, msl: bool = True) -> EarthField:
    """The WMM2025 field at geodetic ``lat_deg``, ``lon_deg``, ``alt_m`` [m] above mean sea level
    (``msl``, as a scenario's home) or above the WGS84 ellipsoid, on ``date``.

    Raises ValueError outside the model's validity or for a place off the earth's surface range."""
    if not WMM_VALID[0] <= date <= WMM_VALID[1]:
        raise ValueError(f"date {date.isoformat()} is outside WMM2025's validity (2024-11-13 to 2030-01-01)")
    if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0 and math.isfinite(alt_m)):
        raise ValueError(f"no magnetic field at latitude {lat_deg}, longitude {lon_deg}, altitude {alt_m}")
    from wmm import wmm_calc

    model = wmm_calc()
    model.setup_time(date.year, date.month, date.day)
    model.setup_env(lat_deg, lon_deg, alt_m, unit="m", msl=msl)
    f = model.get_all()
    return EarthField(*(float(np.ravel(f[k])[0]) for k in ("f", "dec", "inc")))


def preload() -> None:
    """Import the model's implementation now (most of a first evaluation's time), so that a
    lookup in a running loop takes milliseconds."""
    import wmm  # noqa: F401
