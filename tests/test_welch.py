"""The flight review's spectrum (quadnav.analysis.style.welch_psd) against SciPy's Welch with
its defaults, on white noise, a tone and odd and even segment lengths."""

import numpy as np
import pytest
from scipy.signal import welch

from quadnav.analysis.style import welch_psd


@pytest.mark.parametrize("nperseg", [256, 255, 1024])
def test_welch_psd_is_scipys(nperseg):
    rng = np.random.default_rng(4)
    t = np.arange(5000) / 200.0
    x = rng.normal(0.0, 0.3, t.size) + 0.8 * np.sin(2 * np.pi * 17.0 * t) + 2.0
    f_ref, p_ref = welch(x, fs=200.0, nperseg=nperseg)
    f, p = welch_psd(x, 200.0, nperseg)
    np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p, p_ref, rtol=1e-10, atol=1e-15)
    # Parseval: the density integrates to the variance (the mean removed per segment)
    assert np.sum(p) * (f[1] - f[0]) == pytest.approx(np.var(x), rel=0.05)
