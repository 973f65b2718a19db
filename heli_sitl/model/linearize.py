"""Linearization of the nonlinear model about a trim: x_dot ~ A dx + B du.

Central finite differences of ``dynamics.derivatives``, kept apart from the trim solve. The
dimensional stability and control derivatives are named as in flight-dynamics texts: ``X_u`` is
d(u_dot)/du [1/s], ``M_q`` is d(q_dot)/dq [1/s], ``L_b_s`` is d(p_dot)/d(b_s) [1/s^2], and so on,
i.e. forces and moments already divided by mass and inertia.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heli_sitl.model import dynamics
from heli_sitl.model import state as S
from heli_sitl.model.trim import Trim

_FORCE_ROW = {"X": S.U, "Y": S.V, "Z": S.W, "L": S.P, "M": S.Q, "N": S.R}
_DERIV_COLS = {
    "u": S.U, "v": S.V, "w": S.W, "p": S.P, "q": S.Q, "r": S.R,
    "phi": S.PHI, "theta": S.THETA, "a_s": S.A_S, "b_s": S.B_S,
}  # fmt: skip


@dataclass(frozen=True)
class Linear:
    """A linear model about a trim, with the state and input names of its rows and columns."""

    A: np.ndarray
    B: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]

    @property
    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    def derivatives(self) -> dict[str, float]:
        """Named dimensional derivatives (X_u, Z_w, M_q, L_b_s, Z_delta_col, ...)."""
        d: dict[str, float] = {}
        for force, row in _FORCE_ROW.items():
            for var, col in _DERIV_COLS.items():
                d[f"{force}_{var}"] = float(self.A[row, col])
            for j, name in enumerate(self.inputs):
                d[f"{force}_{name}"] = float(self.B[row, j])
        return d


def linearize(trim: Trim, p: np.ndarray, e: np.ndarray | None = None, rel_step: float = 1e-6) -> Linear:
    """Jacobians A (15 x 15) and B (15 x 4) of the model at ``trim`` by central differences."""
    ext = S.ext_neutral() if e is None else e
    x0, u0 = trim.x.astype(np.float64), trim.u.astype(np.float64)
    A = np.empty((S.N_STATES, S.N_STATES))
    B = np.empty((S.N_STATES, S.N_INPUTS))
    for j in range(S.N_STATES):
        h = rel_step * max(1.0, abs(x0[j]))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        A[:, j] = (dynamics.f(xp, u0, p, ext) - dynamics.f(xm, u0, p, ext)) / (2 * h)
    for j in range(S.N_INPUTS):
        h = rel_step
        up, um = u0.copy(), u0.copy()
        up[j] += h
        um[j] -= h
        B[:, j] = (dynamics.f(x0, up, p, ext) - dynamics.f(x0, um, p, ext)) / (2 * h)
    return Linear(A=A, B=B, states=S.STATE_NAMES, inputs=S.INPUT_NAMES)
