"""The earth field at the home: the World Magnetic Model against NOAA's published test values, and
the SITL's magnetometer reading that field wherever the scenario puts the home.

Oracle: rows of NOAA NCEI's ``WMM2025_TestValues.txt`` (distributed with the WMM2025 coefficients):
decimal year, height above the WGS84 ellipsoid [km], geodetic latitude, longitude [deg], D, I [deg]
(published to 0.01 deg), F [nT] (to 1e-6 nT). The rows at whole years are used: a date is a day.
"""

from __future__ import annotations

import datetime as dt
import math

import numpy as np
import pytest

from heli_sitl.sim.geomag import FLIGHT_DATE, wmm_field
from heli_sitl.sim.scenario import ScenarioError, scenario_from_dict
from heli_sitl.sim.sensors import MagConfig, SensorConfig, Sensors

NOAA_WMM2025 = [
    (2025.0, 28, 89, -121, -99.77, 88.47, 56214.419888),
    (2025.0, 65, 43, 93, 0.50, 64.10, 55626.621348),
    (2025.0, 51, -33, 109, -5.49, -67.50, 57054.752538),
    (2025.0, 18, 0, 21, 1.29, -26.06, 32594.761714),
    (2026.0, 69, 23, 63, 1.17, 35.92, 42684.549360),
    (2026.0, 74, -57, 3, -22.51, -58.65, 27606.226129),
    (2026.0, 62, -14, 99, -1.43, -44.70, 47058.030120),
    (2027.0, 54, 54, 178, 0.63, 65.46, 49634.202547),
    (2027.0, 44, -43, -111, 24.31, -52.57, 36957.295441),
    (2028.0, 71, 5, -13, -6.47, -17.66, 29724.177504),
    (2028.0, 86, -85, -79, 41.09, -70.25, 49924.018042),
    (2029.0, 57, 34, -13, -1.89, 45.74, 40488.595068),
]


@pytest.mark.filterwarnings("ignore:.*blackout zone")  # the row at 89 N is in it, as published
@pytest.mark.parametrize("row", NOAA_WMM2025, ids=lambda r: f"{r[0]:.0f}_{r[2]}_{r[3]}")
def test_the_field_is_noaas_wmm2025(row):
    year, h_km, lat, lon, dec, inc, total = row
    f = wmm_field(lat, lon, h_km * 1000.0, dt.date(int(year), 1, 1), msl=False)
    assert f.declination_deg == pytest.approx(dec, abs=0.005 + 1e-9)
    assert f.inclination_deg == pytest.approx(inc, abs=0.005 + 1e-9)
    assert f.field_nT == pytest.approx(total, abs=0.01)


def _ned(total_nT: float, dec_deg: float, inc_deg: float) -> np.ndarray:
    """The field vector [gauss] from its elements: X = H cos D, Y = H sin D, Z = F sin I."""
    dec, inc = math.radians(dec_deg), math.radians(inc_deg)
    h = total_nT * 1e-5 * math.cos(inc)
    return np.array([h * math.cos(dec), h * math.sin(dec), total_nT * 1e-5 * math.sin(inc)])


ZURICH = (47.397742, 8.545594, 488.0)  # PX4's SITL home


def test_the_sitl_field_is_the_wmms_at_the_scenarios_home_and_date():
    s = scenario_from_dict(
        {
            "home": dict(zip(("lat_deg", "lon_deg", "alt_m"), ZURICH, strict=True)),
            "sensors": {"mag": {"date": dt.date(2027, 6, 1)}},
        },
        "zurich.toml",
    )
    sensors = Sensors(s.sensors, s.physics.period_us, s.home, np.random.default_rng(1))
    w = wmm_field(*ZURICH, dt.date(2027, 6, 1))
    assert sensors.mag_field == pytest.approx(
        _ned(w.field_nT, w.declination_deg, w.inclination_deg), abs=1e-9
    )
    # Zurich's field is not Singapore's: steep (about 64 deg down) and about 3.5 deg east
    assert 60 < w.inclination_deg < 68 and 2.5 < w.declination_deg < 5 and 47000 < w.field_nT < 49500
    # the default home and date: the WMM's field at the NUS campus on 2026-01-01
    d = Sensors(SensorConfig(), 4000, (1.2966, 103.7764, 25.0), np.random.default_rng(1))
    w = wmm_field(1.2966, 103.7764, 25.0, dt.date(2026, 1, 1))
    assert d.mag_field == pytest.approx(_ned(w.field_nT, w.declination_deg, w.inclination_deg), abs=1e-9)
    # an element the scenario gives replaces the model's; the others stay the model's
    s = scenario_from_dict({"sensors": {"mag": {"inclination_deg": -20.0}}}, "incl.toml")
    m = s.sensors.mag.at(s.home)
    assert m.inclination_deg == -20.0 and m.declination_deg == pytest.approx(w.declination_deg)


@pytest.mark.parametrize(
    "mag, message",
    [
        (
            {"date": dt.date(2031, 1, 1)},
            "'date' must be a date (2026-06-01) within the World Magnetic Model's",
        ),
        ({"date": "2026-01-01"}, "'date' must be a date"),
        ({"field_nT": 0.0}, "'field_nT' must be positive"),
    ],
)
def test_a_bad_date_or_field_is_one_clear_error(mag, message):
    with pytest.raises(ScenarioError, match=re_escape(message)):
        scenario_from_dict({"sensors": {"mag": mag}}, "bad.toml")
    with pytest.raises(ValueError, match=re_escape("MagConfig.at(home)")):
        MagConfig().field_ned()


def re_escape(s: str) -> str:
    import re

    return re.escape(s)


def test_the_bundled_autopilot_takes_the_wmms_declination_at_its_first_fix(helion):
    """As PX4's EKF2 looks the declination up at its GPS position: a heading from a Zurich field is
    not read with Singapore's declination."""
    from autopilot.core import Autopilot

    ap = Autopilot(helion)
    ap.gps(100_000, *ZURICH, np.zeros(3), 3)
    decl = math.degrees(ap.est.cfg.declination)
    assert decl == pytest.approx(wmm_field(*ZURICH, FLIGHT_DATE).declination_deg, abs=1e-9) and decl > 2.5
