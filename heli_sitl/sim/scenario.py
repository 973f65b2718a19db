"""Scenario files: where and in what the vehicle flies (TOML), validated with one clear error.

Every table and key is optional; what is absent takes the documented default (docs/sim.md)::

    format = 1
    seed = 7                                  # the --seed option overrides it
    [home]    lat_deg = 1.2966   lon_deg = 103.7764   alt_m = 25.0   # ground level, MSL
    [start]   north_m = 0.0   east_m = 0.0   heading_deg = 0.0        # resting on the skids
    [wind]    north = 0.0   east = 0.0   down = 0.0                   # air velocity NED [m/s]
              # or: speed = 3.0   from_deg = 270.0                    # meteorological direction
    [turbulence] intensity = "light"          # none | light | moderate | severe, or W20 = 5.0 [m/s]
    [rotor]   run_up_s = 8.0   spool_down_s = 12.0
    [ground]  height = 0.30   stiffness = 3000.0   friction = 0.5   hard_landing_speed = 2.0   ...
    [physics] substeps = 2                    # RK4 steps per sensor period
    [sensors.imu]  rate_hz = 250.0   gyro_noise_density = 8.7e-5   ...
    [sensors.mag]  date = 2026-01-01   # the earth field: the WMM's at the home on that date,
                   field_nT = ...  declination_deg = ...  inclination_deg = ...  # unless given
    [sensors.baro]  [sensors.gps]
    [[gps_outage]] start_s = 30.0   duration_s = 10.0
    [[fault]] unit = "gps"   type = "wrong"   start_s = 40.0   duration_s = 20.0   value = [50.0, 0.0, 0.0]
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_sitl.sim import ground, rotor, sensors
from heli_sitl.sim.environment import W20_INTENSITY, WindConfig
from heli_sitl.sim.faults import TYPES, UNITS, VALUE_SIZE, Fault
from heli_sitl.sim.geomag import FLIGHT_DATE, WMM_VALID
from heli_sitl.sim.vehicle_sim import PhysicsConfig, StartPose

# NUS campus, Singapore (Faculty of Engineering), ground elevation about 25 m MSL
HOME_DEFAULT = (1.2966, 103.7764, 25.0)


class ScenarioError(ValueError):
    """A scenario that cannot be flown; the message names the file, the key and the problem."""


@dataclass(frozen=True)
class Scenario:
    home: tuple[float, float, float] = HOME_DEFAULT
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    sensors: sensors.SensorConfig = field(default_factory=sensors.SensorConfig)
    seed: int | None = None
    source: str = "(defaults)"
    faults: tuple[Fault, ...] = ()


_TOP = {
    "format",
    "seed",
    "home",
    "start",
    "wind",
    "turbulence",
    "rotor",
    "ground",
    "physics",
    "sensors",
    "gps_outage",
    "fault",
}


def _number(where: str, key: str, v: Any, low: float | None = None, high: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ScenarioError(f"{where}: '{key}' must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ScenarioError(f"{where}: '{key}' must be finite, got {v}")
    if low is not None and v < low:
        raise ScenarioError(f"{where}: '{key}' = {v} is below {low}")
    if high is not None and v > high:
        raise ScenarioError(f"{where}: '{key}' = {v} is above {high}")
    return v


def _table(where: str, data: dict[str, Any], name: str) -> dict[str, Any]:
    t = data.get(name, {})
    if not isinstance(t, dict):
        raise ScenarioError(f"{where}: '{name}' must be a table ([{name}])")
    return t


def _check_keys(where: str, table: str, t: dict[str, Any], known: set[str]) -> None:
    unknown = sorted(set(t) - known)
    if unknown:
        raise ScenarioError(
            f"{where}: [{table}] unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})"
        )


def _dataclass_from(
    where: str,
    table: str,
    t: dict[str, Any],
    cls: type,
    positive: set[str],
    signed: frozenset[str] = frozenset(),
) -> Any:
    """A config dataclass from a table of numbers: unknown keys rejected, values >= 0 (> 0 in
    ``positive``, any sign in ``signed``)."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    _check_keys(where, table, t, set(fields))
    values: dict[str, Any] = {}
    for k, v in t.items():
        default = getattr(cls(), k)
        if isinstance(default, tuple):
            if not isinstance(v, list) or len(v) != len(default):
                raise ScenarioError(f"{where}: [{table}] '{k}' must be a list of {len(default)} numbers")
            values[k] = tuple(_number(f"{where}: [{table}]", k, c) for c in v)
            continue
        x = _number(f"{where}: [{table}]", k, v, low=None if k in signed else 0.0)
        if k in positive and x <= 0:
            raise ScenarioError(f"{where}: [{table}] '{k}' must be positive, got {x}")
        values[k] = int(x) if isinstance(default, int) else x
    return cls(**values)


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read and validate a scenario file (None: the defaults)."""
    if path is None:
        return Scenario()
    where = str(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"{where}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: not valid TOML ({exc})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{where}: cannot read ({exc})") from None
    return scenario_from_dict(data, where)


def scenario_from_dict(data: dict[str, Any], where: str = "scenario") -> Scenario:
    """A validated :class:`Scenario` from parsed TOML."""
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise ScenarioError(
            f"{where}: unknown top-level key(s) {', '.join(unknown)} (known: {', '.join(sorted(_TOP))})"
        )
    if data.get("format", 1) != 1:
        raise ScenarioError(f"{where}: format {data.get('format')!r} is not supported (1 is)")
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ScenarioError(f"{where}: 'seed' must be a non-negative integer, got {seed!r}")

    h = _table(where, data, "home")
    _check_keys(where, "home", h, {"lat_deg", "lon_deg", "alt_m"})
    home = (
        _number(f"{where}: [home]", "lat_deg", h.get("lat_deg", HOME_DEFAULT[0]), -89.0, 89.0),
        _number(f"{where}: [home]", "lon_deg", h.get("lon_deg", HOME_DEFAULT[1]), -180.0, 180.0),
        _number(f"{where}: [home]", "alt_m", h.get("alt_m", HOME_DEFAULT[2]), -500.0, 9000.0),
    )

    s = _table(where, data, "start")
    _check_keys(where, "start", s, {"north_m", "east_m", "heading_deg"})
    start = StartPose(
        north=_number(f"{where}: [start]", "north_m", s.get("north_m", 0.0), -1e5, 1e5),
        east=_number(f"{where}: [start]", "east_m", s.get("east_m", 0.0), -1e5, 1e5),
        heading=math.radians(
            _number(f"{where}: [start]", "heading_deg", s.get("heading_deg", 0.0), -360, 360)
        ),
    )

    w = _table(where, data, "wind")
    _check_keys(where, "wind", w, {"north", "east", "down", "speed", "from_deg"})
    if ("speed" in w or "from_deg" in w) and ({"north", "east", "down"} & set(w)):
        raise ScenarioError(f"{where}: [wind] give either north/east/down or speed/from_deg, not both")
    if "speed" in w or "from_deg" in w:
        spd = _number(f"{where}: [wind]", "speed", w.get("speed", 0.0), 0.0, 30.0)
        frm = math.radians(_number(f"{where}: [wind]", "from_deg", w.get("from_deg", 0.0), -360, 360))
        steady = (-spd * math.cos(frm), -spd * math.sin(frm), 0.0)
    else:
        steady = tuple(
            _number(f"{where}: [wind]", k, w.get(k, 0.0), -30.0, 30.0) for k in ("north", "east", "down")
        )

    tb = _table(where, data, "turbulence")
    _check_keys(where, "turbulence", tb, {"intensity", "W20"})
    if "intensity" in tb and "W20" in tb:
        raise ScenarioError(f"{where}: [turbulence] give either intensity or W20, not both")
    W20 = 0.0
    if "intensity" in tb:
        name = tb["intensity"]
        if name != "none" and name not in W20_INTENSITY:
            raise ScenarioError(
                f"{where}: [turbulence] intensity {name!r} unknown (none, {', '.join(W20_INTENSITY)})"
            )
        W20 = 0.0 if name == "none" else W20_INTENSITY[name]
    elif "W20" in tb:
        W20 = _number(f"{where}: [turbulence]", "W20", tb["W20"], 0.0, 40.0)

    rot = _dataclass_from(
        where, "rotor", _table(where, data, "rotor"), rotor.RotorConfig, {"run_up_s", "spool_down_s"}
    )
    skids = _dataclass_from(
        where, "ground", _table(where, data, "ground"), ground.SkidConfig,
        {"length", "width", "height", "stiffness", "slip_speed", "hard_landing_speed"},
    )  # fmt: skip

    ph = _table(where, data, "physics")
    _check_keys(where, "physics", ph, {"substeps"})
    substeps = ph.get("substeps", 2)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= 100:
        raise ScenarioError(f"{where}: [physics] 'substeps' must be an integer 1..100, got {substeps!r}")

    sens = _table(where, data, "sensors")
    _check_keys(where, "sensors", sens, {"imu", "mag", "baro", "gps"})
    sub = {k: _table(f"{where}", sens, k) for k in ("imu", "mag", "baro", "gps")}
    imu = _dataclass_from(
        where, "sensors.imu", sub["imu"], sensors.ImuConfig, {"rate_hz", "gyro_bias_tau", "accel_bias_tau"}
    )
    mag_t = dict(sub["mag"])
    date = mag_t.pop("date", FLIGHT_DATE)
    mag = _dataclass_from(
        where, "sensors.mag", mag_t, sensors.MagConfig, {"rate_hz", "field_nT"},
        frozenset({"inclination_deg", "declination_deg"}),
    )  # fmt: skip
    if not (-90 <= (mag.inclination_deg or 0) <= 90 and -180 <= (mag.declination_deg or 0) <= 180):
        raise ScenarioError(
            f"{where}: [sensors.mag] inclination must be within +-90 deg, declination +-180 deg"
        )
    if type(date) is not datetime.date or not WMM_VALID[0] <= date <= WMM_VALID[1]:
        raise ScenarioError(
            f"{where}: [sensors.mag] 'date' must be a date (2026-06-01) within the World Magnetic "
            f"Model's validity, 2024-11-13 to 2030-01-01, got {date!r}"
        )
    mag = dataclasses.replace(mag, date=date)
    baro = _dataclass_from(
        where,
        "sensors.baro",
        sub["baro"],
        sensors.BaroConfig,
        {"rate_hz", "drift_tau"},
        frozenset({"temperature_offset"}),
    )
    gps = _dataclass_from(where, "sensors.gps", sub["gps"], sensors.GpsConfig, {"rate_hz", "wander_tau"})

    period = 1e6 / imu.rate_hz
    if abs(period - round(period)) > 1e-9 or not 50.0 <= imu.rate_hz <= 1000.0:
        raise ScenarioError(
            f"{where}: [sensors.imu] rate_hz = {imu.rate_hz} must be 50..1000 Hz "
            "with a whole-microsecond period"
        )
    for name, cfg in (("mag", mag), ("baro", baro), ("gps", gps)):
        if cfg.rate_hz > imu.rate_hz:
            raise ScenarioError(
                f"{where}: [sensors.{name}] rate_hz = {cfg.rate_hz} exceeds the IMU rate {imu.rate_hz}"
            )

    outages_raw = data.get("gps_outage", [])
    if not isinstance(outages_raw, list):
        raise ScenarioError(f"{where}: 'gps_outage' must be an array of tables ([[gps_outage]])")
    outages = []
    for i, o in enumerate(outages_raw):
        if not isinstance(o, dict):
            raise ScenarioError(f"{where}: [[gps_outage]] #{i + 1} must be a table")
        _check_keys(where, f"gps_outage #{i + 1}", o, {"start_s", "duration_s"})
        if "start_s" not in o or "duration_s" not in o:
            raise ScenarioError(f"{where}: [[gps_outage]] #{i + 1} needs start_s and duration_s")
        outages.append(
            sensors.Outage(
                _number(f"{where}: [[gps_outage]] #{i + 1}", "start_s", o["start_s"], 0.0),
                _number(f"{where}: [[gps_outage]] #{i + 1}", "duration_s", o["duration_s"], 0.0),
            )
        )

    faults = _faults(where, data.get("fault", []))
    physics = PhysicsConfig(
        period_us=round(period),
        substeps=substeps,
        start=start,
        wind=WindConfig(steady_ned=steady, turbulence_W20=W20),  # type: ignore[arg-type]
        skids=skids,
        rotor=rot,
    )
    sensor_cfg = sensors.SensorConfig(imu=imu, mag=mag, baro=baro, gps=gps, gps_outages=tuple(outages))
    return Scenario(home=home, physics=physics, sensors=sensor_cfg, seed=seed, source=where, faults=faults)


def _faults(where: str, raw: Any) -> tuple[Fault, ...]:
    """The ``[[fault]]`` tables: unit, type, start_s, optional duration_s, value for "wrong"."""
    if not isinstance(raw, list):
        raise ScenarioError(f"{where}: 'fault' must be an array of tables ([[fault]])")
    out = []
    for i, f in enumerate(raw):
        here = f"{where}: [[fault]] #{i + 1}"
        if not isinstance(f, dict):
            raise ScenarioError(f"{here} must be a table")
        _check_keys(where, f"fault #{i + 1}", f, {"unit", "type", "start_s", "duration_s", "value"})
        unit, kind = f.get("unit"), f.get("type")
        if unit not in UNITS:
            raise ScenarioError(f"{here}: unit {unit!r} unknown (known: {', '.join(UNITS)})")
        if kind not in TYPES:
            raise ScenarioError(f"{here}: type {kind!r} unknown (known: {', '.join(TYPES)})")
        if "start_s" not in f:
            raise ScenarioError(f"{here} needs start_s")
        start = _number(here, "start_s", f["start_s"], 0.0)
        duration = _number(here, "duration_s", f["duration_s"], 0.0) if "duration_s" in f else math.inf
        if duration <= 0.0:
            raise ScenarioError(f"{here}: duration_s must be positive, got {duration}")
        value: tuple[float, ...] = ()
        if kind == "wrong":
            v = f.get("value")
            n = VALUE_SIZE[unit]
            if not isinstance(v, list) or len(v) != n:
                raise ScenarioError(f"{here}: a 'wrong' {unit} fault needs value = a list of {n} number(s)")
            value = tuple(_number(here, "value", c, -1e6, 1e6) for c in v)
        elif "value" in f:
            raise ScenarioError(f"{here}: value applies to type 'wrong' only")
        out.append(Fault(unit, kind, start, duration, value))
    return tuple(out)
