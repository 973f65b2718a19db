"""Fixed-step fourth-order Runge-Kutta integration of the model, single and batched.

Integration is kept apart from the equations: every function here calls
``dynamics.derivatives`` and holds the inputs ``u`` and the exogenous vector ``e`` constant over a
step (zero-order hold, as a servo command sampled by an autopilot). The step ``dt`` is the caller's.

Batched functions take parameter and exogenous arrays with either one row (shared by all
trajectories) or one row per trajectory, and run the trajectories in parallel threads.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from heli_sitl.model import state as S
from heli_sitl.model._jit import kernel, parallel_kernel
from heli_sitl.model.dynamics import derivatives

# scratch rows: k1..k4, the intermediate state, the discarded outputs of the inner stages
WORK_SHAPE = (6, max(S.N_STATES, S.N_OUT))


@kernel
def rk4_step_into(
    x: np.ndarray,
    u: np.ndarray,
    p: np.ndarray,
    e: np.ndarray,
    dt: float,
    x_next: np.ndarray,
    work: np.ndarray,
    out: np.ndarray,
) -> None:
    """One RK4 step from ``x`` into ``x_next``; ``work`` is a scratch array of shape WORK_SHAPE.

    ``out`` receives the auxiliary outputs evaluated at the start of the step.
    """  # fmt: skip
    n = x.shape[0]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    scratch = work[5]
    derivatives(x, u, p, e, k1, out)
    for i in range(n):
        tmp[i] = x[i] + 0.5 * dt * k1[i]
    derivatives(tmp, u, p, e, k2, scratch)
    for i in range(n):
        tmp[i] = x[i] + 0.5 * dt * k2[i]
    derivatives(tmp, u, p, e, k3, scratch)
    for i in range(n):
        tmp[i] = x[i] + dt * k3[i]
    derivatives(tmp, u, p, e, k4, scratch)
    for i in range(n):
        x_next[i] = x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@kernel
def rk4_step(x: np.ndarray, u: np.ndarray, p: np.ndarray, e: np.ndarray, dt: float) -> np.ndarray:
    """One RK4 step; returns the new state."""
    x_next = np.empty_like(x)
    work = np.empty(WORK_SHAPE)
    out = np.empty(S.N_OUT)
    rk4_step_into(x, u, p, e, dt, x_next, work, out)
    return x_next


@kernel
def simulate(
    x0: np.ndarray, U: np.ndarray, p: np.ndarray, e: np.ndarray, dt: float, substeps: int
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate from ``x0`` through the input table ``U`` (n, 4), one row per sample period.

    Each sample period ``dt`` is split into ``substeps`` RK4 steps. Returns the states (n + 1, 15),
    row k at time k dt, and the outputs (n + 1, N_OUT) at the same instants (the last row with
    the last inputs held).
    """
    n = U.shape[0]
    X = np.empty((n + 1, x0.shape[0]))
    OUT = np.empty((n + 1, S.N_OUT))
    work = np.empty(WORK_SHAPE)
    out = np.empty(S.N_OUT)
    h = dt / substeps
    X[0] = x0
    x = x0.copy()
    x_next = np.empty_like(x0)
    for k in range(n):
        for j in range(substeps):
            rk4_step_into(x, U[k], p, e, h, x_next, work, out)
            if j == 0:
                OUT[k] = out
            x[:] = x_next
        X[k + 1] = x
    if n > 0:
        k1 = np.empty_like(x0)
        derivatives(x, U[n - 1], p, e, k1, out)
        OUT[n] = out
    else:
        k1 = np.empty_like(x0)
        derivatives(x, np.zeros(S.N_INPUTS), p, e, k1, out)
        OUT[0] = out
    return X, OUT


@parallel_kernel
def step_batch(
    X: np.ndarray, U: np.ndarray, P: np.ndarray, E: np.ndarray, dt: float, nsteps: int
) -> np.ndarray:
    """Advance B trajectories (rows of X, (B, 15)) by ``nsteps`` RK4 steps with inputs U (B, 4).

    P is (1 or B, N_PARAMS) and E is (1 or B, N_EXT). Returns the new states (B, 15).
    """
    B = X.shape[0]
    Xn = np.empty_like(X)
    for b in prange(B):
        work = np.empty(WORK_SHAPE)
        out = np.empty(S.N_OUT)
        x = X[b].copy()
        x_next = np.empty_like(x)
        p = P[b % P.shape[0]]
        e = E[b % E.shape[0]]
        for _ in range(nsteps):
            rk4_step_into(x, U[b], p, e, dt, x_next, work, out)
            x[:] = x_next
        Xn[b] = x
    return Xn


@parallel_kernel
def simulate_batch(
    X0: np.ndarray, U: np.ndarray, P: np.ndarray, E: np.ndarray, dt: float, substeps: int
) -> np.ndarray:
    """Integrate B trajectories from X0 (B, 15) through their input tables U (B, n, 4).

    P is (1 or B, N_PARAMS), E is (1 or B, N_EXT). Returns the states (B, n + 1, 15).
    """
    B = X0.shape[0]
    n = U.shape[1]
    nx = X0.shape[1]
    Xs = np.empty((B, n + 1, nx))
    h = dt / substeps
    for b in prange(B):
        work = np.empty(WORK_SHAPE)
        out = np.empty(S.N_OUT)
        x = X0[b].copy()
        x_next = np.empty(nx)
        p = P[b % P.shape[0]]
        e = E[b % E.shape[0]]
        Xs[b, 0] = x
        for k in range(n):
            for _ in range(substeps):
                rk4_step_into(x, U[b, k], p, e, h, x_next, work, out)
                x[:] = x_next
            Xs[b, k + 1] = x
    return Xs
