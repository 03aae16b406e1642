"""The floor from a merged world-frame cloud, and the levelling that puts it at z = 0.

The floor is the lowest large horizontal plane: RANSAC (open3d `segment_plane`) finds planes
among the points whose normal is near the current +Z, each is refined by least squares on its
inliers, and the one with the scene above it is kept. `level_world` then turns its normal onto
+Z by the smallest rotation (so headings are kept) and lowers it to z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from calib.rigid import rigid_transform, skew

UP = np.array([0.0, 0.0, 1.0])
NORMAL_RADIUS_VOXELS = 3.0  # normals from the neighbours within 3 voxels
NORMAL_MAX_NEIGHBOURS = 30
RANSAC_ITERATIONS = 1000
REFINE_ROUNDS = 2  # least squares, new inliers, least squares again


@dataclass(frozen=True)
class FloorFit:
    """The plane normal . p + offset_m = 0 (world frame), normal unit and pointing up."""

    normal: np.ndarray  # (3,)
    offset_m: float
    inlier_count: int
    rmse_m: float  # RMS distance of the inliers to the plane

    @property
    def tilt_deg(self) -> float:
        """The angle between the floor's normal and the world's +Z."""
        return float(np.degrees(np.arccos(np.clip(self.normal @ UP, -1.0, 1.0))))

    @property
    def height_m(self) -> float:
        """The floor's height below the world origin, along +Z: z = -offset / n_z at x = y = 0."""
        return float(-self.offset_m / self.normal[2])


def fit_floor(points_world_m: np.ndarray, voxel_m: float = 0.03, max_tilt_deg: float = 10.0,
              distance_m: float = 0.02, min_inliers: int = 500, max_planes: int = 8,
              seed: int = 0) -> FloorFit:
    """The floor of a merged cloud (n, 3), world frame, metres: among the points whose normal
    lies within max_tilt_deg of +Z, up to max_planes RANSAC planes of at least min_inliers
    points (inliers within distance_m), each refined by `plane_least_squares`; the floor is the
    one the most of the horizontal points lie above (the lowest, measured where the scene is)."""
    points = _checked_points(points_world_m)
    horizontal = _horizontal_points(points, voxel_m, max_tilt_deg)
    candidates = _horizontal_planes(horizontal, distance_m, min_inliers, max_planes,
                                    max_tilt_deg, seed)
    if not candidates:
        raise ValueError(f"no horizontal plane found: {len(horizontal)} of {len(points)} points "
                         f"face within {max_tilt_deg:g}° of +Z, none on a plane of "
                         f"{min_inliers} points or more")
    # ties (a floor found in two pieces) go to the larger piece
    return max(candidates, key=lambda floor: (round(_fraction_above(floor, horizontal, distance_m),
                                                    3), floor.inlier_count))


def plane_least_squares(points_m: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The plane minimising the squared orthogonal distances (total least squares):

        (n, d) = argmin_{|n| = 1} sum_k (n . p_k + d)^2,   d = -n . mean(p),

    n the right singular vector of the centred points with the smallest singular value, turned
    to +Z. -> (n, d, RMS distance)."""
    centroid = points_m.mean(axis=0)
    _, singular_values, vt = np.linalg.svd(points_m - centroid, full_matrices=False)
    normal = vt[-1] if vt[-1] @ UP >= 0 else -vt[-1]
    return normal, float(-normal @ centroid), float(singular_values[-1] / np.sqrt(len(points_m)))


def level_world(floor: FloorFit) -> np.ndarray:
    """levelled_from_world (4x4): the smallest rotation R with R n = +Z (about the axis n x Z,
    Rodrigues), then the shift along Z that puts the floor at z = 0: a floor point has
    (R p)_z = n . p = -d, so t = (0, 0, d)."""
    rotation = smallest_rotation(np.asarray(floor.normal, dtype=np.float64), UP)
    return rigid_transform(rotation, np.array([0.0, 0.0, floor.offset_m]))


def smallest_rotation(from_unit: np.ndarray, to_unit: np.ndarray) -> np.ndarray:
    """The rotation by the smallest angle taking one unit vector onto another (not opposite):
    R = I + [v]x + [v]x^2 / (1 + c), v = a x b, c = a . b."""
    a = from_unit / np.linalg.norm(from_unit)
    b = to_unit / np.linalg.norm(to_unit)
    v, c = np.cross(a, b), float(a @ b)
    if c <= -1.0 + 1e-12:
        raise ValueError("the floor's normal points straight down: cannot level by a tilt")
    v_x = skew(v)
    return np.eye(3) + v_x + v_x @ v_x / (1.0 + c)


# --- steps ---------------------------------------------------------------------------------------


def _checked_points(points_world_m) -> np.ndarray:
    points = np.asarray(points_world_m, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"the floor fit needs an (n, 3) cloud, got {points.shape}")
    return points[np.isfinite(points).all(axis=1)]


def _horizontal_points(points, voxel_m, max_tilt_deg) -> np.ndarray:
    """The voxel-downsampled points whose (unoriented) normal lies within max_tilt_deg of Z."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).voxel_down_sample(voxel_m)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(
        radius=NORMAL_RADIUS_VOXELS * voxel_m, max_nn=NORMAL_MAX_NEIGHBOURS))
    facing_up = np.abs(np.asarray(cloud.normals) @ UP) >= np.cos(np.radians(max_tilt_deg))
    return np.asarray(cloud.points)[facing_up]


def _horizontal_planes(points, distance_m, min_inliers, max_planes, max_tilt_deg, seed
                       ) -> list[FloorFit]:
    """Planes peeled off one by one: RANSAC, then least squares on its inliers."""
    o3d.utility.random.seed(seed)  # RANSAC draws: the same cloud gives the same floor
    planes, remaining = [], points
    for _ in range(max_planes):
        if len(remaining) < max(min_inliers, 3):
            break
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(remaining))
        _, inliers = cloud.segment_plane(distance_m, 3, RANSAC_ITERATIONS)
        if len(inliers) < min_inliers:
            break
        plane = _refined(remaining, np.asarray(inliers), distance_m)
        if plane.inlier_count >= min_inliers and plane.tilt_deg <= max_tilt_deg:
            planes.append(plane)
        keep = np.ones(len(remaining), dtype=bool)
        keep[inliers] = False
        remaining = remaining[keep]
    return planes


def _refined(points, inliers, distance_m) -> FloorFit:
    """Least squares on the RANSAC inliers, then on the points within distance_m of that."""
    chosen = points[inliers]
    normal, offset, rmse = plane_least_squares(chosen)
    for _ in range(REFINE_ROUNDS - 1):
        near = np.abs(points @ normal + offset) <= distance_m
        if near.sum() < 3:
            break
        chosen = points[near]
        normal, offset, rmse = plane_least_squares(chosen)
    return FloorFit(normal, offset, len(chosen), rmse)


def _fraction_above(floor: FloorFit, points, distance_m) -> float:
    """How many of the points lie above the plane (beyond its inlier band)."""
    return float(np.mean(points @ floor.normal + floor.offset_m > -distance_m))
