"""The reduced coupled rotor-fuselage hover model of the frequency-domain identification, Eqs 51-56.

State x = (p, q, a_s, b_s), input u = (delta_lat, delta_lon), output y = (p, q). The diagonal
flapping terms are -1/(tau_mr + tau_sb) (the paper prints them without the minus sign; with it
the model has the paper's stable eigenvalues and agrees with Eqs 47-48).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heli_sitl.model.params import Vehicle

# Table 5 (identified by CIFER)
TABLE5 = {
    "L_bs": 583.50,  # s^-2
    "M_as": 265.30,  # s^-2
    "tau_e": 0.299,  # tau_mr + tau_sb, s
    "A_bs_c": 2.223,  # tau_mr A_bs / (tau_mr + tau_sb), s^-1
    "B_as_c": 2.448,  # tau_mr B_as / (tau_mr + tau_sb), s^-1
}
HOVER_STATES = ("p", "q", "a_s", "b_s")
HOVER_INPUTS = ("delta_lat", "delta_lon")


@dataclass(frozen=True)
class HoverParams:
    """Parameters of Eq 51: spring derivatives, effective time constant, couplings, input gains."""

    L_bs: float
    M_as: float
    tau_e: float
    A_bs_c: float
    B_as_c: float
    A_lon_eff: float
    B_lat_eff: float


def input_gains(vehicle: Vehicle, tau_e: float) -> tuple[float, float]:
    """(A_lon_eff, B_lat_eff) of Eq 54 [rad/s]."""
    K_sb = vehicle["K_sb"]
    return (
        (vehicle["A_lon"] + K_sb * vehicle["C_lon"]) / tau_e,
        (vehicle["B_lat"] + K_sb * vehicle["D_lat"]) / tau_e,
    )


def spring_derivatives(vehicle: Vehicle) -> tuple[float, float]:
    """(L_bs, M_as) = (m g H_mr + K_beta) / (J_xx, J_yy), Eq 53 [1/s^2]."""
    k = vehicle["m"] * vehicle["g"] * vehicle["H_mr"] + vehicle["K_beta"]
    return k / vehicle["J_xx"], k / vehicle["J_yy"]


def from_table5(vehicle: Vehicle) -> HoverParams:
    """Eq 51 parameters as identified in Table 5 (input gains from the vehicle's linkage, Eq 54)."""
    t = TABLE5
    A_lon_eff, B_lat_eff = input_gains(vehicle, t["tau_e"])
    return HoverParams(t["L_bs"], t["M_as"], t["tau_e"], t["A_bs_c"], t["B_as_c"], A_lon_eff, B_lat_eff)


def from_vehicle(vehicle: Vehicle) -> HoverParams:
    """Eq 51 parameters predicted from a vehicle file (Eqs 40-44, 53-54)."""
    tau_mr, tau_sb = vehicle["tau_mr"], vehicle["tau_sb"]
    tau_e = tau_mr + tau_sb
    L_bs, M_as = spring_derivatives(vehicle)
    A_lon_eff, B_lat_eff = input_gains(vehicle, tau_e)
    return HoverParams(
        L_bs, M_as, tau_e, tau_mr * vehicle["A_bs"] / tau_e, tau_mr * vehicle["B_as"] / tau_e,
        A_lon_eff, B_lat_eff,
    )  # fmt: skip


def state_space(hp: HoverParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of Eqs 51-52."""
    k = 1.0 / hp.tau_e
    A = np.array(
        [
            [0.0, 0.0, 0.0, hp.L_bs],
            [0.0, 0.0, hp.M_as, 0.0],
            [0.0, -1.0, -k, hp.A_bs_c],
            [-1.0, 0.0, hp.B_as_c, -k],
        ]
    )
    B = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, hp.A_lon_eff], [hp.B_lat_eff, 0.0]])
    C = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    return A, B, C


def modes(hp: HoverParams) -> list[dict[str, float]]:
    """Eigenvalues of Eq 51 with damping ratio and natural frequency, largest frequency first."""
    ev = np.linalg.eigvals(state_space(hp)[0])
    ev = sorted(ev, key=lambda z: (-abs(z), z.imag))
    return [
        {"re": float(z.real), "im": float(z.imag), "wn": float(abs(z)), "zeta": float(-z.real / abs(z))}
        for z in ev
    ]


def frequency_response(hp: HoverParams, omega: np.ndarray) -> np.ndarray:
    """Complex responses (len(omega), 2 outputs, 2 inputs) of Eqs 51-52."""
    A, B, C = state_space(hp)
    eye = np.eye(4)
    return np.array([C @ np.linalg.solve(1j * w * eye - A, B) for w in omega])
