"""Step 3: Reynolds number and aspect ratio per airfoil (Table 4), lift slopes from published data.

Reynolds number Re = rho V l / mu. For the rotating airfoils (main rotor blade, tail rotor blade,
stabilizer bar paddle) the reference point is the middle of the airfoil's span: V = Omega r_ref with
r_ref = R_mr / 2, R_tr / 2 and (R_sb_in + R_sb_out) / 2 (the paper's 0.353, 0.064 and 0.272 m, which it
calls chord lengths), and l is the chord. The stabilizers are isosceles triangles of base b and height
h; l is half the height and V a reference airspeed (the paper does not state it). Aspect ratio: R / c
for the blades (the paper's Table 4 values), (R_sb_out - R_sb_in) / c_sb for the paddle, b^2 / S for
the triangles.

Lift-curve slopes and C_D0 come from the shipped table ``airfoil_data.toml`` (sources cited there): the
data set of the same shape with the nearest aspect ratio, as the paper does; optionally corrected to
the airfoil's own aspect ratio by the lifting-line relation a = a0 / (1 + a0 / (pi e AR)).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

DATA_FILE = Path(__file__).resolve().parent / "airfoil_data.toml"
MU_AIR = 1.789e-5  # dynamic viscosity of air, ISA sea level 15 deg C [Pa s]


@dataclass(frozen=True)
class Dataset:
    key: str
    shape: str
    aspect_ratio: float
    C_la: float
    C_D0: float | None
    reynolds: tuple[float, float] | None
    source: str


@dataclass(frozen=True)
class Airfoil:
    """One airfoil of Table 4 with its estimate."""

    name: str
    shape: str
    reynolds: float
    aspect_ratio: float
    C_la: float
    C_D0: float | None
    dataset: str
    source: str
    corrected: bool


def load_datasets(path: Path = DATA_FILE) -> list[Dataset]:
    """The published data sets of the shipped table."""
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    out = []
    for key, d in data["datasets"].items():
        re = d.get("reynolds")
        out.append(
            Dataset(
                key,
                d["shape"],
                float(d["aspect_ratio"]),
                float(d["C_la"]),
                float(d["C_D0"]) if "C_D0" in d else None,
                tuple(re) if re else None,
                d["source"],
            )
        )
    return out


def reynolds(rho: float, speed: float, length: float, mu: float = MU_AIR) -> float:
    """Re = rho V l / mu."""
    return rho * speed * length / mu


def finite_wing_slope(a0: float, aspect_ratio: float, e: float = 0.9) -> float:
    """Lifting-line lift-curve slope a = a0 / (1 + a0 / (pi e AR)) [1/rad] (AR = inf gives a0)."""
    if math.isinf(aspect_ratio):
        return a0
    return a0 / (1.0 + a0 / (math.pi * e * aspect_ratio))


def section_slope(a: float, aspect_ratio: float, e: float = 0.9) -> float:
    """Inverse of :func:`finite_wing_slope`: the section slope a0 behind a wing slope a."""
    if math.isinf(aspect_ratio):
        return a
    k = a / (math.pi * e * aspect_ratio)
    if k >= 1.0:
        raise ValueError(f"lift slope {a} is impossible for aspect ratio {aspect_ratio}")
    return a / (1.0 - k)


def choose(shape: str, aspect_ratio: float, datasets: list[Dataset]) -> Dataset:
    """The data set of the same shape with the nearest aspect ratio (log scale)."""
    same = [d for d in datasets if d.shape.lower() == shape.lower()]
    if not same:
        shapes = sorted({d.shape for d in datasets})
        raise ValueError(f"no published data for airfoil shape {shape!r} (the table has {shapes})")

    def dist(d: Dataset) -> float:
        return math.inf if math.isinf(d.aspect_ratio) else abs(math.log(aspect_ratio / d.aspect_ratio))

    return min(same, key=dist)


def estimate(
    name: str,
    shape: str,
    reynolds_number: float,
    aspect_ratio: float,
    datasets: list[Dataset],
    correct_aspect_ratio: bool = False,
    e: float = 0.9,
) -> Airfoil:
    """Lift slope (and C_D0) of one airfoil from the nearest published data set."""
    d = choose(shape, aspect_ratio, datasets)
    C_la = d.C_la
    if correct_aspect_ratio:
        C_la = finite_wing_slope(section_slope(d.C_la, d.aspect_ratio, e), aspect_ratio, e)
    return Airfoil(
        name, shape, reynolds_number, aspect_ratio, C_la, d.C_D0, d.key, d.source, correct_aspect_ratio
    )


def table4(
    v: dict[str, float],
    fins: dict[str, dict[str, float]],
    fin_airspeed: float,
    shapes: dict[str, str],
    mu: float = MU_AIR,
    correct_aspect_ratio: bool = False,
    datasets: list[Dataset] | None = None,
) -> dict[str, Airfoil]:
    """Table 4 (Reynolds number, aspect ratio) and the lift-slope estimate of every airfoil.

    ``v`` holds rho, Omega_mr, n_tr, R_mr, c_mr, R_tr, c_tr, R_sb_in, R_sb_out, c_sb; ``fins`` the
    triangle ``base`` and ``height`` of horizontal_stabilizer and vertical_stabilizer [m].
    """
    ds = load_datasets() if datasets is None else datasets
    rho, Om = v["rho"], v["Omega_mr"]
    Om_tr = v["n_tr"] * Om
    r_sb = 0.5 * (v["R_sb_in"] + v["R_sb_out"])
    geo = {
        "main_rotor_blade": (Om * v["R_mr"] / 2, v["c_mr"], v["R_mr"] / v["c_mr"]),
        "tail_rotor_blade": (Om_tr * v["R_tr"] / 2, v["c_tr"], v["R_tr"] / v["c_tr"]),
        "stabilizer_bar": (Om * r_sb, v["c_sb"], (v["R_sb_out"] - v["R_sb_in"]) / v["c_sb"]),
    }
    for fin in ("horizontal_stabilizer", "vertical_stabilizer"):
        b, h = fins[fin]["base"], fins[fin]["height"]
        if b <= 0 or h <= 0:
            raise ValueError(f"{fin}: triangle base and height must be positive")
        geo[fin] = (fin_airspeed, h / 2, b * b / (b * h / 2))
    out = {}
    for name, (speed, length, ar) in geo.items():
        out[name] = estimate(
            name, shapes[name], reynolds(rho, speed, length, mu), ar, ds, correct_aspect_ratio
        )
    return out
