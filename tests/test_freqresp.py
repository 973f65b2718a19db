"""Frequency responses from time histories against exactly known discrete systems (scipy.signal)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from heli_sitl import freqresp as fr

DT = 0.01
N = 6000


def _system():
    """A lightly damped second-order system, wn = 10 rad/s, zeta = 0.2, discretized (Tustin)."""
    b, a, _ = signal.cont2discrete(([100.0], [1.0, 4.0, 100.0]), DT, method="bilinear")
    return b.ravel(), a


def _truth(b, a, omega):
    return signal.freqz(b, a, worN=omega * DT)[1]


def test_siso_response_matches_the_known_system_where_coherent():
    rng = np.random.default_rng(7)
    b, a = _system()
    x = rng.standard_normal(N)
    y = signal.lfilter(b, a, x) + 0.05 * rng.standard_normal(N)
    r = fr.estimate(DT, x, y)
    good = r.coherence > 0.9
    assert good.sum() > 40
    err = np.abs(r.H[good] / _truth(b, a, r.omega[good]) - 1.0)
    assert np.median(err) < 0.03
    # the reported random error bounds the actual error (3 sigma, nearly everywhere)
    assert np.mean(err < 3.0 * r.random_error[good] + 0.01) > 0.95
    # where the output is below the noise the coherence says so
    assert np.min(r.coherence[r.omega > 150]) < 0.5
    mag, ph = r.bode()
    assert mag.shape == ph.shape == r.omega.shape


def test_noise_free_response_has_unit_coherence_and_exact_gain():
    t = np.arange(N) * DT
    rng = np.random.default_rng(3)
    x = rng.standard_normal(N)
    y = 2.5 * x  # a pure gain
    r = fr.estimate(t, x, y, windows_s=(5.0, 10.0))
    assert np.allclose(r.H, 2.5, rtol=1e-9)
    assert np.allclose(r.coherence, 1.0, atol=1e-9)
    assert np.allclose(r.Gyy, 6.25 * r.Gxx, rtol=1e-9)


def test_unrelated_signals_have_low_coherence():
    rng = np.random.default_rng(11)
    r = fr.estimate(DT, rng.standard_normal(N), rng.standard_normal(N))
    assert np.median(r.coherence) < 0.2


def test_miso_conditioning_removes_a_correlated_second_input():
    rng = np.random.default_rng(5)
    b, a = _system()
    x1 = rng.standard_normal(N)
    x2 = 0.8 * x1 + 0.6 * rng.standard_normal(N)  # correlated, like a feedback input
    y = signal.lfilter(b, a, x1) + 0.5 * x2 + 0.02 * rng.standard_normal(N)
    m = fr.estimate_miso(DT, np.column_stack([x1, x2]), y[:, None])
    band = (m.omega > 1.0) & (m.omega < 40.0)
    H1 = m.H[band, 0, 0]
    assert np.median(np.abs(H1 / _truth(b, a, m.omega[band]) - 1.0)) < 0.05
    assert np.median(np.abs(m.H[band, 0, 1] - 0.5)) < 0.05
    assert np.median(m.multiple_coherence[band, 0]) > 0.98
    assert np.min(m.multiple_coherence[band, 0]) > 0.9
    # the SISO estimate of y/x1 is biased by the correlated x2: it is not the system
    s = fr.estimate(DT, x1, y, omega=m.omega[band])
    assert np.median(np.abs(s.H / _truth(b, a, m.omega[band]) - 1.0)) > 0.2
    p = m.pair(0, 0)
    assert np.allclose(p.H, m.H[:, 0, 0])


def test_several_records_are_averaged_not_joined():
    rng = np.random.default_rng(2)
    b, a = _system()
    xs = [rng.standard_normal(3000) for _ in range(2)]
    ys = [signal.lfilter(b, a, x) for x in xs]
    r = fr.estimate(DT, xs, ys, windows_s=(5.0, 10.0))
    band = (r.omega > 2.0) & (r.omega < 40.0)
    assert np.median(np.abs(r.H[band] / _truth(b, a, r.omega[band]) - 1.0)) < 0.03


def test_bode_of_known_values():
    mag, ph = fr.bode(np.array([10.0, -1j * 10.0]))
    assert np.allclose(mag, [20.0, 20.0])
    assert np.allclose(ph, [0.0, -90.0])


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="sample period"):
        fr.estimate(-0.01, np.ones(100), np.ones(100))
    with pytest.raises(ValueError, match="no window fits"):
        fr.estimate(DT, np.ones(100), np.ones(100), windows_s=(5.0,))
    with pytest.raises(ValueError, match="non-finite"):
        fr.estimate(DT, np.full(1000, np.nan), np.ones(1000), windows_s=(2.0,))
    t = np.cumsum(np.r_[0.0, np.full(500, DT), np.full(499, 2 * DT)])
    with pytest.raises(ValueError, match="evenly spaced"):
        fr.estimate(t, np.ones(1000), np.ones(1000), windows_s=(2.0,))


def test_windows_with_too_few_segments_are_not_trusted():
    rng = np.random.default_rng(4)
    x, y = rng.standard_normal(2000), rng.standard_normal(2000)  # unrelated: true coherence 0
    # one 15-s window over a 20-s record gives a single segment, whose coherence is 1 by construction
    with pytest.raises(ValueError, match="no window gives"):
        fr.estimate(DT, x, y, windows_s=(15.0,))
    # few averages bias the coherence of unrelated signals upwards: 3 segments against 19
    w = fr.log_grid(7.0, 150.0, 40)
    few = fr.estimate(DT, x, y, windows_s=(10.0,), min_segments=3, omega=w)
    many = fr.estimate(DT, x, y, windows_s=(2.0,), omega=w)
    assert np.median(few.coherence) > 2.0 * np.median(many.coherence)
