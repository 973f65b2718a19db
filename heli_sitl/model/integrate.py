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

from heli_sitl.compiled import kernel, parallel_kernel
from heli_sitl.model import state as S
from heli_sitl.model.dynamics import LANES, REC_ROWS, derivatives, derivatives_lanes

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


@kernel
def rk4_lanes_into(
    X: np.ndarray,
    U: np.ndarray,
    Pm: np.ndarray,
    Em: np.ndarray,
    n: int,
    dt: float,
    X_next: np.ndarray,
    work: np.ndarray,
    OUT: np.ndarray,
    rec: np.ndarray,
) -> None:
    """One RK4 step of rows 0..n-1 of X (LANES, 15) together; ``work`` is (6, LANES, 15) scratch."""
    nx = X.shape[1]
    k1, k2, k3, k4, tmp, scratch = work[0], work[1], work[2], work[3], work[4], work[5]
    derivatives_lanes(X, U, Pm, Em, n, k1, OUT, rec)
    for lane in range(n):
        for i in range(nx):
            tmp[lane, i] = X[lane, i] + 0.5 * dt * k1[lane, i]
    derivatives_lanes(tmp, U, Pm, Em, n, k2, scratch, rec)
    for lane in range(n):
        for i in range(nx):
            tmp[lane, i] = X[lane, i] + 0.5 * dt * k2[lane, i]
    derivatives_lanes(tmp, U, Pm, Em, n, k3, scratch, rec)
    for lane in range(n):
        for i in range(nx):
            tmp[lane, i] = X[lane, i] + dt * k3[lane, i]
    derivatives_lanes(tmp, U, Pm, Em, n, k4, scratch, rec)
    for lane in range(n):
        for i in range(nx):
            X_next[lane, i] = X[lane, i] + dt / 6.0 * (
                k1[lane, i] + 2.0 * k2[lane, i] + 2.0 * k3[lane, i] + k4[lane, i]
            )


@kernel
def _gather_rows(A: np.ndarray, start: int, n: int, out: np.ndarray) -> None:
    """Rows start..start+n-1 of A into out, a one-row A broadcast."""
    for lane in range(n):
        out[lane] = A[(start + lane) % A.shape[0]]


@kernel
def _lane_block(X: np.ndarray, P: np.ndarray, E: np.ndarray, nu: int, start: int, n: int) -> tuple:
    """Buffers of one block of LANES trajectories, with rows start..start+n-1 of X, P, E gathered.

    Returns (states, next states, inputs, parameters, exogenous rows, RK4 work, outputs, scratch).
    """
    nx = X.shape[1]
    Xb = np.zeros((LANES, nx))
    Pm = np.zeros((LANES, P.shape[1]))
    Em = np.zeros((LANES, E.shape[1]))
    _gather_rows(X, start, n, Xb)
    _gather_rows(P, start, n, Pm)
    _gather_rows(E, start, n, Em)
    return (
        Xb, np.zeros((LANES, nx)), np.zeros((LANES, nu)), Pm, Em, np.zeros((6, LANES, nx)),
        np.zeros((LANES, S.N_OUT)), np.zeros((REC_ROWS, LANES)),
    )  # fmt: skip


@parallel_kernel
def step_batch(
    X: np.ndarray, U: np.ndarray, P: np.ndarray, E: np.ndarray, dt: float, nsteps: int
) -> np.ndarray:
    """Advance B trajectories (rows of X, (B, 15)) by ``nsteps`` RK4 steps with inputs U (B, 4).

    P is (1 or B, N_PARAMS) and E is (1 or B, N_EXT). Returns the new states (B, 15). The
    trajectories are advanced LANES at a time, blocks in parallel threads.
    """
    B = X.shape[0]
    Xn = np.empty_like(X)
    n_blocks = (B + LANES - 1) // LANES
    for blk in prange(n_blocks):
        start = blk * LANES
        n = min(LANES, B - start)
        Xb, Xb_next, Ub, Pm, Em, work, OUT, rec = _lane_block(X, P, E, U.shape[1], start, n)
        _gather_rows(U, start, n, Ub)
        for _ in range(nsteps):
            rk4_lanes_into(Xb, Ub, Pm, Em, n, dt, Xb_next, work, OUT, rec)
            Xb, Xb_next = Xb_next, Xb
        for lane in range(n):
            Xn[start + lane] = Xb[lane]
    return Xn


@parallel_kernel
def simulate_batch(
    X0: np.ndarray, U: np.ndarray, P: np.ndarray, E: np.ndarray, dt: float, substeps: int
) -> np.ndarray:
    """Integrate B trajectories from X0 (B, 15) through their input tables U (B, n, 4).

    Each sample period ``dt`` is split into ``substeps`` RK4 steps. P is (1 or B, N_PARAMS), E is
    (1 or B, N_EXT). Returns the states (B, n + 1, 15). LANES trajectories at a time, blocks in
    parallel threads.
    """
    B, nx = X0.shape
    n_t = U.shape[1]
    Xs = np.empty((B, n_t + 1, nx))
    h = dt / substeps
    n_blocks = (B + LANES - 1) // LANES
    for blk in prange(n_blocks):
        start = blk * LANES
        n = min(LANES, B - start)
        Xb, Xb_next, Ub, Pm, Em, work, OUT, rec = _lane_block(X0, P, E, U.shape[2], start, n)
        for lane in range(n):
            Xs[start + lane, 0] = Xb[lane]
        for k in range(n_t):
            for lane in range(n):
                Ub[lane] = U[start + lane, k]
            for _ in range(substeps):
                rk4_lanes_into(Xb, Ub, Pm, Em, n, h, Xb_next, work, OUT, rec)
                Xb, Xb_next = Xb_next, Xb
            for lane in range(n):
                Xs[start + lane, k + 1] = Xb[lane]
    return Xs
