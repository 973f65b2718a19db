"""Step 5, fine-tuning: the hover balance gives C_la_mr and C_la_tr; then tau_mr (Eq 43), tau_sb,
C_la_sb (Eqs 40-41), A_bs and B_as from the identified tau_mr + tau_sb and coupling terms.
"""

from __future__ import annotations

from dataclasses import dataclass

from heli_sitl.model.flapping import lock_number_mr, tau_mr_of
from heli_sitl.model.params import Vehicle
from heli_sitl.model.trim import fine_tune


class FineTuneError(ValueError):
    """The identified time constant cannot be split into main-rotor and stabilizer-bar parts."""


@dataclass(frozen=True)
class FineTuneResult:
    values: dict[str, float]  # C_la_mr, C_la_tr, tau_mr, tau_sb, gamma_sb, C_la_sb, A_bs, B_as
    trim: dict[str, float]  # the ten unknowns of the hover balance
    residual: float


def split_time_constant(
    vehicle: Vehicle, C_la_mr: float, tau_e: float, A_bs_c: float, B_as_c: float
) -> dict[str, float]:
    """tau_mr from Eq 43-44, tau_sb = tau_e - tau_mr, C_la_sb from Eqs 40-41, A_bs and B_as.

    A_bs = A_bs_c tau_e / tau_mr and B_as = B_as_c tau_e / tau_mr invert the coupling terms of Eq 51.
    """
    v = vehicle
    gamma_mr = lock_number_mr(v["rho"], v["c_mr"], C_la_mr, v["R_mr"], v["I_beta_mr"])
    tau_mr = tau_mr_of(gamma_mr, v["Omega_mr"], v["e_mr"], v["R_mr"])
    tau_sb = tau_e - tau_mr
    if tau_sb <= 0:
        raise FineTuneError(
            f"identified tau_mr + tau_sb = {tau_e:.4f} s is not larger than tau_mr = {tau_mr:.4f} s from "
            f"C_la_mr = {C_la_mr:.3f}: no stabilizer-bar time constant is left"
        )
    gamma_sb = 16.0 / (tau_sb * v["Omega_mr"])  # Eq 40
    C_la_sb = (
        gamma_sb * v["I_beta_sb"] / (v["rho"] * v["c_sb"] * (v["R_sb_out"] ** 4 - v["R_sb_in"] ** 4))
    )  # Eq 41
    return {
        "tau_mr": tau_mr,
        "tau_sb": tau_sb,
        "gamma_mr": gamma_mr,
        "gamma_sb": gamma_sb,
        "C_la_sb": C_la_sb,
        "A_bs": A_bs_c * tau_e / tau_mr,
        "B_as": B_as_c * tau_e / tau_mr,
    }


def fine_tuning(
    vehicle: Vehicle, delta_col: float, delta_ped: float, tau_e: float, A_bs_c: float, B_as_c: float
) -> FineTuneResult:
    """The paper's last step on a vehicle holding the results of steps 1-4 (lift slopes as start values)."""
    ft = fine_tune(vehicle, delta_col, delta_ped)
    C_la_mr, C_la_tr = ft.values["C_la_mr"], ft.values["C_la_tr"]
    if C_la_mr <= 0 or C_la_tr <= 0:
        raise FineTuneError(
            f"the hover balance gives non-positive lift slopes (C_la_mr = {C_la_mr:.3f}, C_la_tr = "
            f"{C_la_tr:.3f}): check the hover delta_col / delta_ped and the pitch curves"
        )
    split = split_time_constant(vehicle, C_la_mr, tau_e, A_bs_c, B_as_c)
    values = {"C_la_mr": C_la_mr, "C_la_tr": C_la_tr, **split}
    return FineTuneResult(values=values, trim=dict(ft.values), residual=ft.residual)
