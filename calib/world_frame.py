"""kviz's world frame, fixed by the origin marker (id 1, as in the paper) and the floor.

The origin marker's own frame (calib.marker_model: +x right on the print, +y up it, +z out of
it) hangs upright facing the walkway. The world (right-handed, Z up, as Rerun shows it):

- Z: the floor's normal, up (estimated from the merged depth clouds, calib.floor);
- X: the origin marker's +z (the way its print faces) laid into the floor plane;
- Y = Z x X (the print's left, as seen from the front);
- origin: the foot of the origin marker's centre on the floor.

Before the floor is known (the marker stages), the world is the marker frame turned the same
way - X = marker z, Y = marker x, Z = marker y - with its origin at the marker's centre.
"""

from __future__ import annotations

import numpy as np

from calib import rigid

# world_from_marker of the marker stages: marker x -> world Y, y -> Z, z -> X.
WORLD_FROM_ORIGIN_MARKER = np.array(
    [[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def floor_world_from_marker(floor_normal_marker: np.ndarray,
                            floor_offset_m: float) -> np.ndarray:
    """world_from_marker for the origin marker, given the floor plane n . p = d in the marker's
    frame (n unit). n is flipped if needed so that the marker's centre lies above the floor."""
    normal = np.asarray(floor_normal_marker, dtype=np.float64)
    normal = normal / np.linalg.norm(normal)
    offset = float(floor_offset_m) / np.linalg.norm(floor_normal_marker)
    if offset > 0:  # the marker centre (0) must be on the positive side: n . 0 - d > 0
        normal, offset = -normal, -offset
    facing = np.array([0.0, 0.0, 1.0])
    x_axis = facing - (facing @ normal) * normal
    if np.linalg.norm(x_axis) < 1e-3:
        raise ValueError("the origin marker lies flat on the floor: its facing sets no heading")
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(normal, x_axis)
    world_from_marker_rotation = np.stack([x_axis, y_axis, normal])  # rows: world axes
    foot_marker = offset * normal  # the marker centre's foot on the floor, marker frame
    return rigid.rigid_transform(world_from_marker_rotation,
                                 -world_from_marker_rotation @ foot_marker)


def floor_in_frame(target_from_source: np.ndarray, normal_source: np.ndarray,
                   offset_m: float) -> tuple[np.ndarray, float]:
    """A plane n . p = d given in the source frame, in the target frame."""
    rotation, translation = target_from_source[:3, :3], target_from_source[:3, 3]
    normal = rotation @ normal_source
    return normal, float(offset_m + normal @ translation)
