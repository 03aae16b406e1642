"""A Butterworth low-pass as second-order sections and its zero-phase (forward-backward)
application, the same filter as scipy.signal's `butter(..., output="sos")` and `sosfiltfilt`
(tests/test_butterworth.py checks them against scipy to 1e-9).

Why not scipy.signal itself: importing it costs 1.3 s on this machine (its array-API layer
parses hundreds of docstrings at import), more than the whole analysis of a 10-s walk, and
every `kviz analyze` paid it (bench/analyze_speed.py).
"""

from __future__ import annotations

import numpy as np


def butter_lowpass_sos(order: int, cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """(n_sections, 6) rows b0 b1 b2 a0 a1 a2 (a0 = 1): the analogue Butterworth prototype,
    pre-warped and mapped by the bilinear transform, poles paired in conjugates."""
    if order < 1 or not 0 < cutoff_hz < rate_hz / 2:
        raise ValueError(f"order {order}, cut-off {cutoff_hz} Hz at {rate_hz} Hz: need order "
                         ">= 1 and 0 < cut-off < rate / 2")
    warped = 2 * rate_hz * np.tan(np.pi * cutoff_hz / rate_hz)
    k = np.arange(order)
    analogue_poles = warped * np.exp(1j * np.pi * (2 * k + order + 1) / (2 * order))
    poles = (2 * rate_hz + analogue_poles) / (2 * rate_hz - analogue_poles)
    sections = []
    upper = sorted((p for p in poles if p.imag > 1e-12), key=lambda p: abs(p.imag))
    for pole in upper:  # a conjugate pair and a double zero at z = -1
        sections.append(_section(np.array([1.0, 2.0, 1.0]),
                                 np.array([1.0, -2 * pole.real, abs(pole) ** 2])))
    for pole in (p for p in poles if abs(p.imag) <= 1e-12):  # odd order: a real pole
        sections.append(_section(np.array([1.0, 1.0, 0.0]),
                                 np.array([1.0, -pole.real, 0.0])))
    return np.array(sections)


def _section(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Scaled to unit gain at DC, as a low-pass section."""
    return np.concatenate([b * a.sum() / b.sum(), a])


def sosfiltfilt(sos: np.ndarray, x: np.ndarray, padlen: int) -> np.ndarray:
    """Zero-phase filtering along axis 0: odd extension by padlen samples at both ends, each
    pass started in the steady state of its first sample (as scipy.signal.sosfiltfilt)."""
    x = np.asarray(x, dtype=np.float64)
    if not 0 <= padlen < x.shape[0]:
        raise ValueError(f"padlen {padlen} must be below the {x.shape[0]} samples")
    extended = _odd_extension(x, padlen)
    zi = _steady_state(sos)
    forward = _sosfilt(sos, extended, zi[:, :, None] * extended[0])
    backward = _sosfilt(sos, forward[::-1], zi[:, :, None] * forward[-1])[::-1]
    return backward[padlen: backward.shape[0] - padlen] if padlen else backward


def _odd_extension(x: np.ndarray, n: int) -> np.ndarray:
    if n == 0:
        return x
    left = 2 * x[0] - x[n:0:-1]
    right = 2 * x[-1] - x[-2:-n - 2:-1]
    return np.concatenate([left, x, right])


def _steady_state(sos: np.ndarray) -> np.ndarray:
    """(n_sections, 2): each section's direct-form-II-transposed state for a constant unit
    input, scaled by the DC gain of the sections before it."""
    states, gain = [], 1.0
    for b0, b1, b2, _a0, a1, a2 in sos:
        # state equations at rest: z0 = b1*u - a1*y + z1, z1 = b2*u - a2*y, with y = b0*u + z0
        system = np.array([[1 + a1, -1.0], [a2, 1.0]])
        rhs = np.array([b1 - a1 * b0, b2 - a2 * b0])
        states.append(np.linalg.solve(system, rhs) * gain)
        gain *= (b0 + b1 + b2) / (1 + a1 + a2)
    return np.array(states)


def _sosfilt(sos: np.ndarray, x: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """Cascade of biquads over axis 0 (every column at once); zi (n_sections, 2, columns)."""
    y = x.reshape(x.shape[0], -1).copy()
    for (b0, b1, b2, _a0, a1, a2), (z0, z1) in zip(sos, zi.reshape(len(sos), 2, -1),
                                                   strict=True):
        z0, z1 = z0.copy(), z1.copy()
        out = np.empty_like(y)
        for n in range(y.shape[0]):
            u = y[n]
            v = b0 * u + z0
            z0 = b1 * u - a1 * v + z1
            z1 = b2 * u - a2 * v
            out[n] = v
        y = out
    return y.reshape(x.shape)
