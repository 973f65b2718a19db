"""Short-horizon replays: from the recorded state at the start of each held-out window, the model
is flown open loop through the recorded inputs for a few seconds (never one long replay: the
helicopter is unstable) and compared with the recording. All windows run as one batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heli_sitl.diagnose.core import Evaluator, ModelSpec, along, delayed
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.augmented import replay_batch
from heli_sitl.model import state as S

REPLAY_CHANNELS = ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi")
_IDX = [S.STATE_NAMES.index(c) for c in REPLAY_CHANNELS]


@dataclass
class Replays:
    """Recorded and replayed channels (B, n, len(REPLAY_CHANNELS)) on held-out windows."""

    t: np.ndarray  # (B, n) absolute time
    recorded: np.ndarray
    model: np.ndarray
    valid: np.ndarray | None = None  # (B, n, len(REPLAY_CHANNELS)): the channel is recorded there

    def rms(self) -> dict[str, float]:
        """Replay error per channel (NaN for a channel not recorded on these windows)."""
        err = self.model - self.recorded
        ok = np.ones(err.shape, dtype=bool) if self.valid is None else self.valid
        out = {}
        for i, c in enumerate(REPLAY_CHANNELS):
            e = err[:, :, i][ok[:, :, i]]
            out[c] = float(np.sqrt(np.mean(e**2))) if e.size else float("nan")
        return out


def replay(ev: Evaluator, spec: ModelSpec, horizon_s: float = 2.0, max_windows: int = 60) -> Replays:
    """Replays of ``spec`` over the held-out windows (at most ``max_windows``, evenly spread), each
    inside its segment."""
    prep = ev.prep
    vec = spec.vectors()
    p = spec.vehicle.p
    _, _, INT, XA, FL, Xt = along(prep, p, vec, ev.integrator_start(p, vec), ev.e0)
    U = delayed(prep, prep.U, vec.delay)
    n = max(2, round(horizon_s / prep.dt))
    starts = [
        i0
        for (i0, _i1), tr in zip(prep.windows, prep.train, strict=True)
        if not tr and i0 + n <= prep.segment_end(i0)
    ]
    if len(starts) > max_windows:
        starts = [starts[int(k)] for k in np.linspace(0, len(starts) - 1, max_windows)]
    B = len(starts)
    X0 = np.empty((B, S.N_STATES))
    XA0 = np.empty((B, Lq.N_XA))
    UB = np.empty((B, n, 4))
    for b, i0 in enumerate(starts):
        x0 = Xt[i0].copy()
        x0[S.DELTA_PED_INT] = INT[i0]
        x0[S.A_S], x0[S.B_S] = FL[i0]
        X0[b] = x0
        XA0[b] = XA[i0]  # effect states as filtered along the recording
        UB[b] = U[i0 : i0 + n]
    Xs = replay_batch(X0, XA0, UB, p, ev.e0, vec.q, prep.dt, 2)[:, :n] if B else np.zeros((0, n, S.N_STATES))
    model = Xs[:, :, _IDX]
    model[:, :, 3:6] += vec.bias[Lq.B_P : Lq.B_R + 1]
    rec = np.stack([prep.X[i0 : i0 + n][:, _IDX] for i0 in starts]) if B else np.zeros((0, n, len(_IDX)))
    t = np.stack([prep.t[i0 : i0 + n] for i0 in starts]) if B else np.zeros((0, n))
    valid = np.ones(rec.shape, dtype=bool)
    if "psi" not in prep.channels:  # the heading was integrated, not recorded: nothing to compare
        valid[:, :, REPLAY_CHANNELS.index("psi")] = False
    elif B:
        j = prep.channels.index("psi")
        valid[:, :, REPLAY_CHANNELS.index("psi")] = np.stack([prep.valid[i0 : i0 + n, j] for i0 in starts])
    return Replays(t, rec, model, valid)
