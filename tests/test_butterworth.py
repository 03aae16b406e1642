"""kviz's Butterworth low-pass and zero-phase filter against scipy.signal (the independent
implementation it stands in for, to spare every kviz command scipy.signal's import)."""

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from gait.butterworth import butter_lowpass_sos
from gait.butterworth import sosfiltfilt as kviz_sosfiltfilt


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("cutoff_hz", [1.0, 6.0, 12.0])
def test_sections_equal_scipys(order, cutoff_hz):
    ours = butter_lowpass_sos(order, cutoff_hz, 30.0)
    theirs = butter(order, cutoff_hz, btype="low", fs=30.0, output="sos")
    # the same filter: same overall response (sections may pair or scale differently)
    w = np.linspace(0, np.pi, 64)
    assert np.allclose(_response(ours, w), _response(theirs, w), atol=1e-9)


@pytest.mark.parametrize("order", [2, 4])
@pytest.mark.parametrize("n_samples", [7, 20, 300])
def test_zero_phase_filtering_equals_scipys(order, n_samples):
    rng = np.random.default_rng(order * 1000 + n_samples)
    x = np.cumsum(rng.normal(size=(n_samples, 3)), axis=0) + 5.0
    padlen = min(3 * (2 * order + 1), n_samples - 1)
    sos = butter(order, 6.0, btype="low", fs=30.0, output="sos")
    expected = sosfiltfilt(sos, x, axis=0, padlen=padlen)
    got = kviz_sosfiltfilt(butter_lowpass_sos(order, 6.0, 30.0), x, padlen=padlen)
    assert np.allclose(got, expected, atol=1e-9)


def test_bad_designs_are_refused():
    with pytest.raises(ValueError, match="cut-off"):
        butter_lowpass_sos(2, 15.0, 30.0)
    with pytest.raises(ValueError, match="padlen"):
        kviz_sosfiltfilt(butter_lowpass_sos(2, 6.0, 30.0), np.zeros((5, 1)), padlen=5)


def _response(sos, w):
    z = np.exp(1j * w)
    h = np.ones_like(z)
    for b0, b1, b2, a0, a1, a2 in sos:
        h *= (b0 + b1 / z + b2 / z**2) / (a0 + a1 / z + a2 / z**2)
    return h
