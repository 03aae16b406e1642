"""The walking frame: progression and lateral axes from the pelvis path and the floor.

    progression: the horizontal direction of travel (unit, world frame)
    lateral:     up x progression, so it points to the walker's left
    up:          the floor normal (world +Z after calibration; detected for mocap files)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WalkingFrame:
    progression: np.ndarray  # (3,) unit
    lateral: np.ndarray  # (3,) unit, to the walker's left
    up: np.ndarray  # (3,) unit

    def along(self, points_m: np.ndarray) -> np.ndarray:
        """(..., 3) -> (...) position along the walking direction, metres."""
        return points_m @ self.progression

    def across(self, points_m: np.ndarray) -> np.ndarray:
        """(..., 3) -> (...) lateral position (positive to the walker's left), metres."""
        return points_m @ self.lateral

    def height(self, points_m: np.ndarray) -> np.ndarray:
        return points_m @ self.up


def walking_frame(pelvis_m: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> WalkingFrame:
    """From a pelvis path (n, 3), NaN where missing, and the floor normal.

    The progression axis is the principal direction of the horizontal pelvis path, signed so
    that the walker moves forward along it.
    """
    pelvis_m = np.asarray(pelvis_m, dtype=np.float64)
    if pelvis_m.ndim != 2 or pelvis_m.shape[1] != 3:
        raise ValueError(f"pelvis_m must have shape (n, 3), got {pelvis_m.shape}")
    up = _unit(np.asarray(up, dtype=np.float64))
    path = pelvis_m[np.isfinite(pelvis_m).all(axis=1)]
    if len(path) < 2:
        raise ValueError("the pelvis is present in fewer than 2 frames: no walking direction")
    horizontal = path - np.outer(path @ up, up)
    centred = horizontal - horizontal.mean(axis=0)
    _, _, right_vectors = np.linalg.svd(centred, full_matrices=False)
    progression = right_vectors[0] - (right_vectors[0] @ up) * up
    progression = _unit(progression)
    if (horizontal[-1] - horizontal[0]) @ progression < 0:
        progression = -progression
    lateral = _unit(np.cross(up, progression))
    return WalkingFrame(progression=progression, lateral=lateral, up=up)


def walking_frame_from_feet(
    left_ankle_m: np.ndarray, right_ankle_m: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)
) -> WalkingFrame:
    """For walks without forward travel (a treadmill): the progression axis is the horizontal
    direction in which the ankles swing past each other most, signed so that the left foot is
    on the left (lateral axis towards the mean left-minus-right ankle offset)."""
    up = _unit(np.asarray(up, dtype=np.float64))
    difference = np.asarray(left_ankle_m) - np.asarray(right_ankle_m)
    difference = difference[np.isfinite(difference).all(axis=1)]
    horizontal = difference - np.outer(difference @ up, up)
    centred = horizontal - horizontal.mean(axis=0)
    _, _, right_vectors = np.linalg.svd(centred, full_matrices=False)
    progression = _unit(right_vectors[0] - (right_vectors[0] @ up) * up)
    lateral = _unit(np.cross(up, progression))
    if horizontal.mean(axis=0) @ lateral < 0:
        progression, lateral = -progression, -lateral
    return WalkingFrame(progression=progression, lateral=lateral, up=up)


def _unit(vector: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(vector)
    if not np.isfinite(norm) or norm == 0:
        raise ValueError(f"cannot normalise {vector}")
    return vector / norm
