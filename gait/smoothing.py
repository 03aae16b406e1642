"""Temporal smoothing that respects gaps: a zero-phase Butterworth low-pass applied to each run
of consecutive finite samples on its own, so that no filter ever reaches across missing data.

The paper filtered both systems' trajectories without naming the filter; 6 Hz is the usual
low-pass cut-off for walking kinematics (Winter, Biomechanics and Motor Control of Human
Movement), kept well below the 15 Hz Nyquist limit of a 30 Hz Kinect.
"""

from __future__ import annotations

import numpy as np

from gait.butterworth import butter_lowpass_sos, sosfiltfilt

CUTOFF_HZ = 6.0
ORDER = 2
# Shorter runs stay as they are: a filter's edge transients would be most of them.
MIN_RUN_SAMPLES = 7


def finite_runs(finite: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the runs of True in a 1-D boolean array."""
    padded = np.concatenate([[False], np.asarray(finite, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[0::2], edges[1::2], strict=True))


def lowpass(series: np.ndarray, rate_hz: float, cutoff_hz: float = CUTOFF_HZ,
            order: int = ORDER) -> np.ndarray:
    """(n, ...) samples along axis 0, NaN where missing -> the same shape, filtered per run."""
    series = np.asarray(series, dtype=np.float64)
    if cutoff_hz >= rate_hz / 2:
        raise ValueError(f"cut-off {cutoff_hz} Hz must be below half the rate {rate_hz} Hz")
    sos = butter_lowpass_sos(order, cutoff_hz, rate_hz)
    flat = series.reshape(series.shape[0], -1)
    out = flat.copy()
    finite = np.isfinite(flat)
    # Columns with the same gaps (the x, y, z of a joint; joints seen together) are filtered
    # together: one call per run instead of one per column.
    _, group_of = np.unique(finite.T, axis=0, return_inverse=True)
    for group in np.unique(group_of):
        columns = np.flatnonzero(group_of == group)
        for start, stop in finite_runs(finite[:, columns[0]]):
            if stop - start >= MIN_RUN_SAMPLES:
                run = flat[start:stop][:, columns]
                out[start:stop, columns] = sosfiltfilt(
                    sos, run, padlen=min(3 * (2 * order + 1), stop - start - 1))
    return out.reshape(series.shape)
