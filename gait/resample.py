"""Resampling one sensor's skeletons onto the recording's 30 Hz grid by linear interpolation
(the paper, "Integrating the information"), never across a gap longer than `max_gap_s`.

A gap is the time between two consecutive valid samples of a joint. The default limit, 0.12 s,
bridges up to two dropped Kinect frames (33 ms apart, with jitter) and nothing longer: across a
longer gap a foot may have swung, and a straight line would invent its path.
"""

from __future__ import annotations

import numpy as np

GRID_RATE_HZ = 30.0
MAX_GAP_S = 0.12


def time_grid(t_first_s: float, t_last_s: float, rate_hz: float = GRID_RATE_HZ) -> np.ndarray:
    """Grid times k / rate_hz (k integer) within [t_first_s, t_last_s]: every sensor of a
    recording lands on the same instants."""
    first = int(np.ceil(t_first_s * rate_hz - 1e-9))
    last = int(np.floor(t_last_s * rate_hz + 1e-9))
    return np.arange(first, last + 1) / rate_hz


def resample(
    times_s: np.ndarray,
    positions_m: np.ndarray,
    valid: np.ndarray,
    grid_s: np.ndarray,
    max_gap_s: float = MAX_GAP_S,
) -> np.ndarray:
    """(n,) times, (n, J, 3) positions, (n, J) validity -> (len(grid_s), J, 3), NaN where a
    grid time is outside the valid samples of a joint or inside a gap longer than max_gap_s."""
    times_s = np.asarray(times_s, dtype=np.float64)
    positions_m = np.asarray(positions_m, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(positions_m).all(axis=-1)
    n_frames, n_joints = valid.shape
    if times_s.shape != (n_frames,) or positions_m.shape != (n_frames, n_joints, 3):
        raise ValueError(
            f"shapes disagree: times {times_s.shape}, positions {positions_m.shape}, "
            f"valid {valid.shape}"
        )
    out = np.full((len(grid_s), n_joints, 3), np.nan)
    for joint in range(n_joints):
        t = times_s[valid[:, joint]]
        if t.size == 0:
            continue
        xyz = positions_m[valid[:, joint], joint]
        out[:, joint] = _interpolate_joint(t, xyz, grid_s, max_gap_s)
    return out


def _interpolate_joint(t: np.ndarray, xyz: np.ndarray, grid_s: np.ndarray,
                       max_gap_s: float) -> np.ndarray:
    result = np.full((len(grid_s), 3), np.nan)
    right = np.searchsorted(t, grid_s, side="left")
    exact = (right < len(t)) & (t[np.minimum(right, len(t) - 1)] == grid_s)
    result[exact] = xyz[right[exact]]
    inside = (right > 0) & (right < len(t)) & ~exact
    left = right - 1
    gap_ok = np.zeros_like(inside)
    gap_ok[inside] = (t[right[inside]] - t[left[inside]]) <= max_gap_s
    use = inside & gap_ok
    if use.any():
        t0, t1 = t[left[use]], t[right[use]]
        w = ((grid_s[use] - t0) / (t1 - t0))[:, None]
        result[use] = (1 - w) * xyz[left[use]] + w * xyz[right[use]]
    return result
