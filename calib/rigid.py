"""Rigid transforms as 4x4 matrices named `target_from_source`, metres.

`apply(target_from_source, points_source)` gives the points in the target frame:
    p_target = R p_source + t.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def rigid_transform(rotation: np.ndarray, translation_m: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = translation_m
    return transform


def invert(target_from_source: np.ndarray) -> np.ndarray:
    """source_from_target."""
    rotation, translation = target_from_source[:3, :3], target_from_source[:3, 3]
    return rigid_transform(rotation.T, -rotation.T @ translation)


def apply(target_from_source: np.ndarray, points_source: np.ndarray) -> np.ndarray:
    """(n, 3) -> (n, 3)."""
    points = np.asarray(points_source, dtype=np.float64)
    return points @ target_from_source[:3, :3].T + target_from_source[:3, 3]


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """The angle of a rotation matrix (0..180 degrees)."""
    cos_angle = np.clip((np.trace(rotation[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos_angle)))


def pose_difference(a_from_b: np.ndarray, c_from_b: np.ndarray) -> tuple[float, float]:
    """How far two estimates of one pose lie apart: (translation m, rotation degrees)."""
    difference = a_from_b @ invert(c_from_b)
    return (float(np.linalg.norm(a_from_b[:3, 3] - c_from_b[:3, 3])),
            rotation_angle_deg(difference[:3, :3]))


def skew(vector: np.ndarray) -> np.ndarray:
    """(3, 3) [v]x, the cross-product matrix: [v]x w = v x w."""
    x, y, z = vector
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def from_vector(vector: np.ndarray) -> np.ndarray:
    """(6,) rotation vector (radians) + translation (m) -> 4x4."""
    return rigid_transform(Rotation.from_rotvec(vector[:3]).as_matrix(), vector[3:])


def to_vector(transform: np.ndarray) -> np.ndarray:
    """4x4 -> (6,) rotation vector (radians) + translation (m)."""
    return np.concatenate([Rotation.from_matrix(transform[:3, :3]).as_rotvec(), transform[:3, 3]])


def kabsch(points_source: np.ndarray, points_target: np.ndarray,
           weights: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """The rigid target_from_source (no scale) minimising sum w |T p_source - p_target|^2
    (Kabsch 1976 / Umeyama 1991 without the scale), and the weighted RMS residual in metres.
    Points (n, 3), n >= 3 and not collinear."""
    source = np.asarray(points_source, dtype=np.float64)
    target = np.asarray(points_target, dtype=np.float64)
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 3:
        raise ValueError(f"kabsch needs two (n, 3) arrays, got {source.shape} and {target.shape}")
    if len(source) < 3:
        raise ValueError(f"kabsch needs at least 3 point pairs, got {len(source)}")
    w = np.ones(len(source)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    source_centre, target_centre = w @ source, w @ target
    covariance = (target - target_centre).T @ ((source - source_centre) * w[:, None])
    u, _, vt = np.linalg.svd(covariance)
    reflection_fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rotation = u @ reflection_fix @ vt
    transform = rigid_transform(rotation, target_centre - rotation @ source_centre)
    residual = apply(transform, source) - target
    return transform, float(np.sqrt(w @ (residual**2).sum(axis=1)))
