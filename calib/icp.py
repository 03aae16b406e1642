"""Multi-way point-to-plane ICP: refines the markers' `world_from_sensor` poses with the surfaces
several sensors see at once (floor, furniture, the marker boards).

1. Each cloud is averaged on a voxel grid in its own frame; each centroid gets a normal facing
   its sensor, a planarity and a standard error. The planar points near another sensor's cloud
   (at the marker poses) are registered.
2. Pairs overlapping by at least `min_overlap` are registered by weighted point-to-plane ICP
   (`icp_iterations`), every iteration recorded.
3. A pose graph (open3d, Levenberg-Marquardt) reconciles the pairs, each weighted by its
   point-to-plane information, with a weak prior holding each sensor to its marker pose.
4. The gauge: one rigid motion puts the rig back where the markers put it, so only relative
   corrections remain (`gauge_correction` says why this one).
5. Safeguards: a pair whose correction exceeds twice the limits stays out of the graph, and so
   (with `consistency_quantile`) does one that disagrees with the marker poses beyond what its
   own information and the markers' prior allow; a sensor
   that moves beyond the limits, or overlaps the others less than before, keeps its marker
   pose, and the graph is solved again without it.

Why not open3d's `registration_icp` and `get_information_matrix_from_point_clouds`: about 90 % of
the shared points are floor, which fixes only height, roll and pitch. Its step wanders along the
nearly free directions (noise-free avenue clouds started at the truth: pairs end 8 mm and 0.13°
off, against 0.1 mm and 0.002° here), it cannot drop pairs whose normals disagree nor weigh noisy
points less, and that information is point-to-point, in the target frame, where open3d's pose
graph reads residuals in the source frame.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree
from scipy.stats import chi2

from calib.rigid import (
    apply,
    from_vector,
    invert,
    kabsch,
    pose_difference,
    skew,
    to_vector,
)

registration = o3d.pipelines.registration

CROP_FACTOR = 2.0  # registration keeps points within about 2 max_correspondence of another cloud
NORMAL_RADIUS_VOXELS = 4.0  # normals from the neighbours within 4 voxels (far depth is noisy)
NORMAL_MAX_NEIGHBOURS = 30
OVERLAP_SAMPLE_POINTS = 6000  # points per sensor that measure its overlap
GAUGE_SAMPLE_POINTS = 2000  # points per sensor that fix the gauge
CONVERGED_STEP_M = 1e-5  # an ICP update below this and the angle below ends a pair's ICP
CONVERGED_STEP_DEG = 1e-4
_KEY_BIAS = 1 << 20  # voxel indices packed 21 bits per axis, biased to be positive
_NEIGHBOUR_OFFSETS = np.array([(dx << 42) + (dy << 21) + dz for dx in (-1, 0, 1)
                               for dy in (-1, 0, 1) for dz in (-1, 0, 1)], dtype=np.int64)


@dataclass(frozen=True)
class IcpIteration:
    """One ICP iteration of one pair, for the viewer; iteration 0 is the marker poses."""

    source_id: str
    target_id: str
    iteration: int
    rmse_m: float  # RMS point-to-plane distance of the correspondences (NaN: none)
    fitness: float  # fraction of the source's registered points with a correspondence


@dataclass(frozen=True)
class PairRegistration:
    """What pairwise ICP found for two overlapping sensors."""

    source_id: str
    target_id: str
    overlap_before: float  # the larger of the two sensors' fractions near the other, marker poses
    fitness: float
    rmse_m: float
    iterations: int
    target_from_source: np.ndarray  # 4x4, ICP's estimate
    information: np.ndarray  # 6x6 (rotation, translation), source frame, 1/m^2 (`icp_iterations`)
    constrained_directions: int  # how many of the 6 directions the pair's surfaces fix
    # e^T C^-1 e of ICP's result against the marker poses (`marker_disagreement`): chi-square
    # with constrained_directions degrees of freedom if both are as good as they claim
    disagreement: float
    # ICP's correction as a motion of the source sensor in its own frame, start^-1 T
    translation_change_m: float
    rotation_change_deg: float
    used: bool  # in the pose graph: it fixes some direction, its correction within twice the
    # limits and (with consistency_quantile) its disagreement within that quantile


@dataclass(frozen=True)
class SensorIcpResult:
    sensor_id: str
    world_from_sensor: np.ndarray  # 4x4, the accepted pose (the initial one if rejected)
    accepted: bool
    reason: str  # one line: why accepted or rejected
    icp_rmse_m: float  # RMS point-to-plane distance to the others' clouds after (NaN: no overlap)
    overlap_before: float  # fraction of its points within max_correspondence of the others
    overlap_after: float
    # the change refinement proposed (for a rejected sensor: the one it did not take)
    translation_change_m: float
    rotation_change_deg: float


@dataclass
class Surface:
    """Planar points of one sensor, its frame: positions, normals facing it, standard errors."""

    points_m: np.ndarray  # (n, 3)
    normals: np.ndarray  # (n, 3)
    sigma_m: np.ndarray  # (n,)
    tree: cKDTree

    def subset(self, index: np.ndarray) -> Surface:
        points = self.points_m[index]
        return Surface(points, self.normals[index], self.sigma_m[index], cKDTree(points))


@dataclass
class _Cloud:
    points_m: np.ndarray  # (n, 3) voxel centroids, sensor frame
    sample_m: np.ndarray  # (<= OVERLAP_SAMPLE_POINTS, 3): the points that measure overlap
    surface: Surface  # its planar points near another sensor's cloud
    surface_keys: np.ndarray  # their voxel keys (world frame at the marker poses)


@dataclass
class MultiwayIcp:
    """Refines world_from_sensor poses by multi-way point-to-plane ICP (see the module doc).

    `fixed_sensor`: None keeps the rig where the markers put it on average (`gauge_correction`);
    a sensor id keeps that sensor exactly at its marker pose (its marker error then passes to
    all the others). A voxel centroid of k depth pixels at depth Z has the standard error
    sigma(Z) / sqrt(k), sigma(Z) = noise_near_m + noise_growth_m_per_m2 (Z - 0.5 m)^2 (the shape
    of Corti et al. 2016). That information counts every point as independent, so it is
    overconfident: marker_sigma_m/deg (tuned on eight simulated avenue rigs with
    bench/calibration_accuracy.py, not a measured marker
    accuracy) set how firmly the markers hold what the surfaces barely fix.
    """

    voxel_m: float = 0.02
    max_correspondence_m: float = 0.05
    max_iterations: int = 30
    max_translation_m: float = 0.05
    max_rotation_deg: float = 2.0
    min_overlap: float = 0.1
    fixed_sensor: str | None = None
    overlap_drop_tolerance: float = 0.02  # overlap lower than before by more than this: a drop
    max_normal_angle_deg: float = 30.0  # correspondences whose normals differ more are dropped
    max_surface_variation: float = 0.01  # planarity: lambda_min / sum(lambda), 0 on a plane
    degenerate_ratio: float = 1e-3  # directions with information below this x the largest: free
    noise_near_m: float = 0.0015
    noise_growth_m_per_m2: float = 0.001
    marker_sigma_m: float = 0.001  # the marker poses' weight against ICP's (see above)
    marker_sigma_deg: float = 0.05
    # None: no consistency check. A probability: a pair whose disagreement with the marker poses
    # lies beyond this quantile of its chi-square distribution stays out of the graph. Meant for
    # a prior that states the markers' real accuracy; with a prior firmer than the markers are
    # good, it would refuse the very corrections ICP is there to make.
    consistency_quantile: float | None = None
    results_: dict[str, SensorIcpResult] = field(default_factory=dict, init=False)
    iterations_: list[IcpIteration] = field(default_factory=list, init=False)
    pairs_: list[PairRegistration] = field(default_factory=list, init=False)

    def refine(self, clouds_sensor_m: dict[str, np.ndarray],
               world_from_sensor: dict[str, np.ndarray]) -> MultiwayIcp:
        """clouds_sensor_m: id -> (n, 3) points in that sensor's frame; world_from_sensor:
        id -> 4x4 marker estimate. Sets results_, iterations_ and pairs_."""
        initial = _checked_poses(clouds_sensor_m, world_from_sensor)
        if self.fixed_sensor is not None and self.fixed_sensor not in initial:
            raise ValueError(f"fixed sensor {self.fixed_sensor} is not among {sorted(initial)}")
        clouds = self._prepare(clouds_sensor_m, initial)
        ids = sorted(clouds)
        pair_overlaps = {(a, b): max(self._pair_overlap(a, b, clouds, initial),
                                     self._pair_overlap(b, a, clouds, initial))
                         for k, a in enumerate(ids) for b in ids[k + 1:]}
        self.iterations_ = []
        self.pairs_ = [self._register_pair(clouds, initial, a, b, overlap)
                       for (a, b), overlap in pair_overlaps.items() if overlap >= self.min_overlap]
        overlap_before = {i: self._overlap(i, clouds, initial)[0] for i in ids}
        poses, refined, rejected = self._solve_with_safeguards(clouds, initial, overlap_before)
        self.results_ = {i: self._result(i, poses, refined, rejected, initial, clouds,
                                         overlap_before[i], pair_overlaps) for i in ids}
        return self

    def prior_information(self) -> np.ndarray:
        """The markers' information on a sensor pose, diag(1/sigma_rad^2 x3, 1/sigma_m^2 x3)."""
        return np.diag([np.radians(self.marker_sigma_deg) ** -2.0] * 3
                       + [self.marker_sigma_m ** -2.0] * 3)

    def depth_noise_m(self, depth_m: np.ndarray) -> np.ndarray:
        return self.noise_near_m + self.noise_growth_m_per_m2 * (np.asarray(depth_m) - 0.5) ** 2

    # --- preparation and overlap -----------------------------------------------------------------

    def _prepare(self, clouds_sensor_m, initial) -> dict[str, _Cloud]:
        centroids = {i: voxel_centroids(c, self.voxel_m) for i, c in clouds_sensor_m.items()}
        crop_m = CROP_FACTOR * self.max_correspondence_m
        keys = {i: _voxel_keys(apply(initial[i], p), crop_m) for i, (p, _) in centroids.items()}
        reach = {i: _dilated(k) for i, k in keys.items()}
        clouds = {}
        for i, (points, counts) in centroids.items():
            others = [reach[j] for j in centroids if j != i]
            near = (np.isin(keys[i], np.concatenate(others)) if others
                    else np.zeros(len(points), dtype=bool))
            normals, variation = surface_normals(points[near], NORMAL_RADIUS_VOXELS * self.voxel_m)
            planar = variation < self.max_surface_variation
            index = np.flatnonzero(near)[planar]
            # the mean of `count` depth pixels: sigma(Z) / sqrt(count)
            sigma = self.depth_noise_m(points[index, 2]) / np.sqrt(counts[index])
            surface = Surface(points[index], normals[planar], sigma,
                              cKDTree(points[index].reshape(-1, 3)))
            sample = points[::max(1, len(points) // OVERLAP_SAMPLE_POINTS)]
            clouds[i] = _Cloud(points, sample, surface, keys[i][index])
        return clouds

    def _pair_overlap(self, sensor_id, other_id, clouds, poses) -> float:
        """The fraction of one sensor's points within max_correspondence of another's surface."""
        distance, _ = _nearest(clouds[sensor_id].sample_m, sensor_id, other_id, clouds, poses,
                               self.max_correspondence_m)
        return float(np.mean(np.isfinite(distance))) if len(distance) else 0.0

    def _overlap(self, sensor_id, clouds, poses) -> tuple[float, float]:
        """(fraction of the sensor's points within max_correspondence of another's surface,
        RMS point-to-plane distance of those to the nearest: sqrt(mean (n_q . (p - q))^2))."""
        sample = clouds[sensor_id].sample_m
        best = np.full(len(sample), np.inf)
        plane_distance = np.full(len(sample), np.nan)
        for other_id in set(clouds) - {sensor_id}:
            distance, index = _nearest(sample, sensor_id, other_id, clouds, poses,
                                       self.max_correspondence_m)
            closer = distance < best
            other = clouds[other_id].surface
            in_other = apply(invert(poses[other_id]) @ poses[sensor_id], sample[closer])
            plane_distance[closer] = np.einsum(
                "ij,ij->i", other.normals[index[closer]], in_other - other.points_m[index[closer]])
            best[closer] = distance[closer]
        found = np.isfinite(best)
        if not found.any():
            return 0.0, float("nan")
        return float(found.mean()), float(np.sqrt(np.mean(plane_distance[found] ** 2)))

    # --- pairs, graph, gauge and safeguards ------------------------------------------------------

    def _register_pair(self, clouds, initial, source_id, target_id, overlap) -> PairRegistration:
        source = _near_part(clouds[source_id], clouds[target_id])
        target = _near_part(clouds[target_id], clouds[source_id])
        start = invert(initial[target_id]) @ initial[source_id]
        transform, records, information, constrained = icp_iterations(
            source, target, start, self.max_correspondence_m, self.max_iterations,
            np.cos(np.radians(self.max_normal_angle_deg)), self.degenerate_ratio)
        self.iterations_ += [IcpIteration(source_id, target_id, k, rmse, fitness)
                             for k, rmse, fitness in records]
        change_m, change_deg = pose_difference(invert(start) @ transform, np.eye(4))
        disagreement = marker_disagreement(transform, start, information,
                                           self.prior_information())
        _, rmse, fitness = records[-1]
        pair = PairRegistration(source_id, target_id, overlap, fitness, rmse, len(records) - 1,
                                transform, information, constrained, disagreement, change_m,
                                change_deg, used=False)
        return dataclasses.replace(pair, used=self._refusal(pair) is None)

    def pair_verdict(self, pair: PairRegistration) -> str:
        """One line: whether a pair went into the pose graph, and if not, why."""
        return self._refusal(pair) or "used"

    def _refusal(self, pair: PairRegistration) -> str | None:
        """Why a pair stays out of the pose graph, or None: the one rule for `used`."""
        if pair.constrained_directions == 0:
            return "left out: its surfaces fix no direction"
        if not self._within_limits(pair):
            return (f"left out: asks {1000 * pair.translation_change_m:.1f} mm and "
                    f"{pair.rotation_change_deg:.2f}° (limit twice {self.max_translation_m:.3f} "
                    f"m, {self.max_rotation_deg:.2f}°)")
        limit = self._consistency_limit(pair)
        if pair.disagreement > limit:
            return (f"left out: disagrees with the marker poses (chi-square "
                    f"{pair.disagreement:.0f}, limit {limit:.0f})")
        return None

    def _within_limits(self, pair: PairRegistration) -> bool:
        # two sensors each moving by the limit, opposite ways: twice the limit between them
        return (pair.translation_change_m <= 2 * self.max_translation_m
                and pair.rotation_change_deg <= 2 * self.max_rotation_deg)

    def _consistency_limit(self, pair: PairRegistration) -> float:
        if self.consistency_quantile is None or pair.constrained_directions == 0:
            return np.inf
        return float(chi2.ppf(self.consistency_quantile, pair.constrained_directions))

    def _solve_with_safeguards(self, clouds, initial, overlap_before):
        """Solves the graph; while a refined sensor breaks a limit, rejects the worst and solves
        again without it. -> (poses, refined ids, id -> (reason, (m, deg) proposed))."""
        rejected: dict[str, tuple[str, tuple[float, float]]] = {}
        while True:
            active = set(clouds) - set(rejected)
            pairs = [p for p in self.pairs_ if p.used and {p.source_id, p.target_id} <= active]
            refined, worst, worst_factor = {}, None, 1.0
            for component in _components(pairs):
                optimised = optimise_pose_graph(component, pairs, initial,
                                                self.prior_information())
                gauge = self._gauge(component, optimised, initial, clouds)
                refined.update({i: gauge @ optimised[i] for i in component})
            poses = {**initial, **refined}
            for component in _components(pairs):
                for i in sorted(set(component) - {self.fixed_sensor}):
                    factor, reason, change = self._check(i, component, poses, initial, clouds,
                                                         overlap_before[i])
                    if factor > worst_factor:
                        worst, worst_factor = (i, (reason, change)), factor
            if worst is None:
                return poses, set(refined), rejected
            rejected[worst[0]] = worst[1]

    def _gauge(self, sensor_ids, poses, initial, clouds) -> np.ndarray:
        """world_from_optimised: the fixed sensor back on its marker pose if it is among them,
        else the least-squares `gauge_correction` of the given sensors."""
        if self.fixed_sensor in sensor_ids:
            return initial[self.fixed_sensor] @ invert(poses[self.fixed_sensor])
        return gauge_correction({i: clouds[i].points_m for i in sensor_ids}, poses, initial)

    def _check(self, i, component, poses, initial, clouds, overlap_before):
        """(factor by which the sensor breaks its worst limit, reason, (m, deg) proposed). Its
        motion is measured with the rig put back by the gauge of the others of its set, so that
        one wrong marker pose, which the gauge shares out, is blamed on itself."""
        others = [j for j in component if j != i]
        moved_m, turned_deg = pose_difference(
            self._gauge(others, poses, initial, clouds) @ poses[i], initial[i])
        overlap = self._overlap(i, clouds, poses)[0]
        dropped = overlap < overlap_before - self.overlap_drop_tolerance
        factor, reason = max(
            (moved_m / self.max_translation_m,
             f"moved {moved_m:.3f} m from its marker estimate (limit "
             f"{self.max_translation_m:.3f} m)"),
            (turned_deg / self.max_rotation_deg,
             f"turned {turned_deg:.2f}° from its marker estimate (limit "
             f"{self.max_rotation_deg:.2f}°)"),
            (1.0 + 1e-9 if dropped else 0.0,
             f"its overlap with the others dropped from {overlap_before:.2f} to {overlap:.2f}"),
            key=lambda check: check[0])
        return factor, f"rejected: {reason}", (moved_m, turned_deg)

    # --- results ---------------------------------------------------------------------------------

    def _result(self, i, poses, refined, rejected, initial, clouds, overlap_before,
                pair_overlaps) -> SensorIcpResult:
        overlap, rmse = self._overlap(i, clouds, poses)
        change = pose_difference(poses[i], initial[i])
        if i in rejected:
            reason, change = rejected[i]
        elif i == self.fixed_sensor and i in refined:
            reason = (f"accepted: the fixed sensor keeps its marker estimate; overlap "
                      f"{overlap_before:.2f} -> {overlap:.2f}")
        elif i in refined:
            fixed = max(p.constrained_directions for p in self._pairs_of(i) if p.used)
            reason = (f"accepted: moved {change[0]:.3f} m and {change[1]:.2f}° from its marker "
                      f"estimate; overlap {overlap_before:.2f} -> {overlap:.2f}; its best pair "
                      f"fixes {fixed} of 6 directions")
        else:
            reason, change = self._unrefined(i, pair_overlaps)
        return SensorIcpResult(i, poses[i], i in refined, reason, rmse, overlap_before, overlap,
                               *change)

    def _unrefined(self, sensor_id, pair_overlaps) -> tuple[str, tuple[float, float]]:
        """Why a sensor kept its marker pose unrefined, and the change its set-aside pairs asked."""
        pairs = self._pairs_of(sensor_id)
        set_aside = [p for p in pairs if p.constrained_directions > 0 and not p.used]
        too_far = [p for p in set_aside if not self._within_limits(p)]
        if set_aside and not too_far and not any(p.used for p in pairs):
            worst = max(set_aside, key=lambda p: p.disagreement)
            other = worst.target_id if worst.source_id == sensor_id else worst.source_id
            return (f"rejected: ICP against {other} disagrees with the marker poses "
                    f"(chi-square {worst.disagreement:.0f} with {worst.constrained_directions} "
                    f"degrees of freedom, limit {self._consistency_limit(worst):.0f})"), (
                        worst.translation_change_m, worst.rotation_change_deg)
        if too_far and not any(p.used for p in pairs):
            worst = max(too_far, key=lambda p: max(p.translation_change_m / self.max_translation_m,
                                                   p.rotation_change_deg / self.max_rotation_deg))
            other = worst.target_id if worst.source_id == sensor_id else worst.source_id
            change = (worst.translation_change_m, worst.rotation_change_deg)
            return (f"rejected: ICP against {other} would move it {change[0]:.3f} m and "
                    f"{change[1]:.2f}° (limit twice {self.max_translation_m:.3f} m, "
                    f"{self.max_rotation_deg:.2f}°)"), change
        mine = {(b if a == sensor_id else a): v for (a, b), v in pair_overlaps.items()
                if sensor_id in (a, b)}
        if not mine:
            return "not refined: there is no other sensor", (0.0, 0.0)
        if pairs:
            return "not refined: every sensor it overlaps was rejected", (0.0, 0.0)
        best = max(mine, key=mine.get)
        return (f"not refined: overlaps no other sensor enough (best {mine[best]:.2f} with "
                f"{best}, needs {self.min_overlap:.2f})"), (0.0, 0.0)

    def _pairs_of(self, sensor_id) -> list[PairRegistration]:
        return [p for p in self.pairs_ if sensor_id in (p.source_id, p.target_id)]


# --- ICP ---------------------------------------------------------------------------------------


def icp_iterations(source: Surface, target: Surface, target_from_source: np.ndarray,
                   max_correspondence_m: float, max_iterations: int, min_normal_cos: float,
                   degenerate_ratio: float
                   ) -> tuple[np.ndarray, list[tuple[int, float, float]], np.ndarray, int]:
    """Weighted point-to-plane ICP. Each iteration pairs every source point p (normal m) with
    its nearest target point q (normal n) within max_correspondence_m of T p, keeps the pairs
    with (R m) . n >= min_normal_cos, and takes one Gauss-Newton step

        T <- exp(x) T,   x = argmin sum_c w_c (r_c + J_c x)^2,
        r_c = n . (T p - q),   J_c = ((T p) x n, n),   w_c = 1 / (sigma_p^2 + sigma_q^2)

    (x: rotation vector and translation, target frame) along the directions the surfaces fix
    (`fixed_directions`), until a step is below CONVERGED_STEP_M and CONVERGED_STEP_DEG.
    The information returned is that of the result in open3d's pose-graph convention, whose
    residual lin(T^-1 X_t^-1 X_s) is a small motion e of the source frame, T exp(e) p:

        H = sum_c w_c K_c^T K_c,   K_c = (p x n_s, n_s),   n_s = R^T n   (source frame),

    restricted to its fixed directions, so the graph does not read "not measured" as "measured
    unchanged". -> (target_from_source, [(iteration, rmse_m, fitness)] from iteration 0 = the
    start, H, the number of fixed directions)."""
    transform = np.asarray(target_from_source, dtype=np.float64)
    records, converged = [], False
    for iteration in range(max_iterations + 1):
        found, moved, normals, residual, weight = _correspondences(
            source, target, transform, max_correspondence_m, min_normal_cos)
        records.append((iteration, _rms(residual), len(residual) / max(len(source.points_m), 1)))
        if converged or iteration == max_iterations or len(residual) < 6:
            break
        jacobian = np.hstack([np.cross(moved, normals), normals])
        basis, eigenvalues, scale = fixed_directions((jacobian * weight[:, None]).T @ jacobian,
                                                     _lever_m(moved), degenerate_ratio)
        gradient = jacobian.T @ (weight * residual)
        step = -(basis @ ((basis.T @ (gradient / scale)) / eigenvalues)) / scale
        transform = from_vector(step) @ transform
        converged = (np.linalg.norm(step[3:]) < CONVERGED_STEP_M
                     and np.degrees(np.linalg.norm(step[:3])) < CONVERGED_STEP_DEG)
    points, normals_source = source.points_m[found], normals @ transform[:3, :3]
    jacobian = np.hstack([np.cross(points, normals_source), normals_source])
    basis, eigenvalues, scale = fixed_directions((jacobian * weight[:, None]).T @ jacobian,
                                                 _lever_m(points), degenerate_ratio)
    information = ((basis * eigenvalues) @ basis.T) * np.outer(scale, scale)
    return transform, records, information, len(eigenvalues)


def marker_disagreement(icp_target_from_source: np.ndarray, marker_target_from_source: np.ndarray,
                        information: np.ndarray, prior_information: np.ndarray) -> float:
    """How far ICP's relative pose lies from the markers', in their combined uncertainty:

        d2 = e^T (H^-1 + C)^-1 e   in the directions H fixes,
        e = lin(T_icp^-1 T_marker)      (a motion of the source frame, as H's)
        C = P^-1 + Ad P^-1 Ad^T,   Ad = Ad(T_marker^-1)

    H the pair's information, P the markers' information on each sensor pose (in its own
    frame): the source's error as it is, the target's carried into the source frame, where its
    turn moves the source by the lever arm between them. Chi-square with as many degrees of
    freedom as H fixes directions when both are right."""
    error = to_vector(invert(icp_target_from_source) @ marker_target_from_source)
    eigenvalues, vectors = np.linalg.eigh(information)
    fixed = eigenvalues > 1e-12 * max(eigenvalues.max(), 1e-300)
    if not fixed.any():
        return 0.0
    basis = vectors[:, fixed]
    prior_covariance = np.linalg.inv(prior_information)
    adjoint = _adjoint(invert(marker_target_from_source))
    relative = prior_covariance + adjoint @ prior_covariance @ adjoint.T
    covariance = np.diag(1.0 / eigenvalues[fixed]) + basis.T @ relative @ basis
    projected = basis.T @ error
    return float(projected @ np.linalg.solve(covariance, projected))


def _adjoint(transform: np.ndarray) -> np.ndarray:
    """6x6 adjoint of a rigid motion on (rotation, translation) vectors:
    T exp(x) T^-1 = exp(Ad x), Ad = [[R, 0], [[t]x R, R]]."""
    rotation = transform[:3, :3]
    adjoint = np.zeros((6, 6))
    adjoint[:3, :3] = adjoint[3:, 3:] = rotation
    adjoint[3:, :3] = skew(transform[:3, 3]) @ rotation
    return adjoint


def fixed_directions(information: np.ndarray, lever_m: float, degenerate_ratio: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The directions a 6x6 (rotation, translation) information fixes (degeneracy-aware, as
    Zhang, Kaess & Singh 2016): with rotations scaled by the lever arm, so that both parts are
    metres of point motion, H_s = V diag(l) V^T, and the directions with l >= degenerate_ratio
    max(l) are fixed (a floor alone leaves x, y and the heading free).
    -> (V restricted to them (6, k), their l (k,), the scale (6,): H_s = H / (scale scale^T))."""
    scale = np.array([max(lever_m, 1e-6)] * 3 + [1.0] * 3)
    if not np.isfinite(information).all() or not information.any():
        return np.zeros((6, 0)), np.zeros(0), scale
    eigenvalues, vectors = np.linalg.eigh(information / np.outer(scale, scale))
    fixed = eigenvalues > degenerate_ratio * eigenvalues.max()
    return vectors[:, fixed], eigenvalues[fixed], scale


def _correspondences(source: Surface, target: Surface, transform, max_correspondence_m,
                     min_normal_cos):
    """(source indices, T p, target normals, residuals n . (T p - q), weights) of the pairs."""
    moved = apply(transform, source.points_m)
    distance, index = target.tree.query(moved, distance_upper_bound=max_correspondence_m,
                                        workers=-1)
    found = np.flatnonzero(np.isfinite(distance))
    index = index[found]
    agree = np.einsum("ij,ij->i", source.normals[found] @ transform[:3, :3].T,
                      target.normals[index]) >= min_normal_cos
    found, index = found[agree], index[agree]
    normals = target.normals[index]
    residual = np.einsum("ij,ij->i", normals, moved[found] - target.points_m[index])
    weight = 1.0 / (source.sigma_m[found] ** 2 + target.sigma_m[index] ** 2)
    return found, moved[found], normals, residual, weight


def _lever_m(points_m: np.ndarray) -> float:
    """RMS distance of points from their frame's origin: metres of motion per radian."""
    return float(np.sqrt(np.mean(np.sum(points_m**2, axis=1)))) if len(points_m) else 0.0


# --- pose graph and gauge ----------------------------------------------------------------------


def optimise_pose_graph(component: list[str], pairs: list[PairRegistration],
                        initial: dict[str, np.ndarray], prior_information: np.ndarray
                        ) -> dict[str, np.ndarray]:
    """The poses X_i = world_from_sensor_i of one connected set of sensors minimising

        sum_pairs e_st^T H_st e_st + sum_i e_i^T P e_i,
        e_st = lin(T_ts^-1 X_t^-1 X_s),   e_i = lin(X0_i^-1 X_i)   (6-vectors, source frame)

    with T_ts a pair's ICP target_from_source, H_st its information, X0_i the marker poses and
    P the markers' (weak) information, as edges to a node fixed at the world origin (open3d's
    reference node). The priors settle what no pair fixes in each sensor's own frame, instead of
    the damping of open3d's updates exp(d) X, d in the world frame, where a turn moves a sensor."""
    index = {sensor_id: k + 1 for k, sensor_id in enumerate(component)}  # 0: the world
    graph = registration.PoseGraph()
    graph.nodes.append(registration.PoseGraphNode(np.eye(4)))
    for sensor_id in component:
        graph.nodes.append(registration.PoseGraphNode(initial[sensor_id]))
        graph.edges.append(registration.PoseGraphEdge(index[sensor_id], 0, initial[sensor_id],
                                                      prior_information, uncertain=False))
    for pair in pairs:
        if pair.source_id in index and pair.target_id in index:
            graph.edges.append(registration.PoseGraphEdge(
                index[pair.source_id], index[pair.target_id], pair.target_from_source,
                pair.information, uncertain=False))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        registration.global_optimization(
            graph, registration.GlobalOptimizationLevenbergMarquardt(),
            registration.GlobalOptimizationConvergenceCriteria(),
            registration.GlobalOptimizationOption(reference_node=0))
    return {sensor_id: np.asarray(graph.nodes[k].pose) for sensor_id, k in index.items()}


def gauge_correction(points_sensor_m: dict[str, np.ndarray], optimised: dict[str, np.ndarray],
                     initial: dict[str, np.ndarray]) -> np.ndarray:
    """The one rigid motion C = world_from_optimised that puts the optimised rig back where the
    markers put it, in the least-squares sense over what the sensors see:

        C = argmin_C sum_i (1 / n_i) sum_k |C X_i p_ik - X0_i p_ik|^2   (weighted Kabsch)

    X_i optimised, X0_i marker poses, p_ik sensor i's points. The markers that fix the world
    stand in the scene the sensors see, so the scene should move as little as possible; each
    sensor weighs the same, so independent marker errors average out rather than one passing to
    all (as with a fixed sensor); and scene points weigh a turn by the displacement it causes
    where the sensors look, so no exchange rate between metres and degrees is needed."""
    sources, targets, weights = [], [], []
    for sensor_id, points in points_sensor_m.items():
        sample = points[::max(1, len(points) // GAUGE_SAMPLE_POINTS)]
        sources.append(apply(optimised[sensor_id], sample))
        targets.append(apply(initial[sensor_id], sample))
        weights.append(np.full(len(sample), 1.0 / len(sample)))
    return kabsch(np.concatenate(sources), np.concatenate(targets), np.concatenate(weights))[0]


# --- point clouds ------------------------------------------------------------------------------


def voxel_centroids(points_m: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) -> ((k, 3) the mean of the finite points in each occupied voxel, (k,) counts)."""
    points = np.asarray(points_m, dtype=np.float64)
    points = points[np.isfinite(points).all(axis=1)]
    _, inverse, counts = np.unique(_voxel_keys(points, voxel_m), return_inverse=True,
                                   return_counts=True)
    sums = np.stack([np.bincount(inverse, points[:, axis], len(counts)) for axis in range(3)], 1)
    return sums / counts[:, None], counts


def surface_normals(points_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) points in a sensor's frame -> ((n, 3) unit normals facing the sensor's origin,
    (n,) surface variation l0 / (l0 + l1 + l2) of the neighbourhood covariance's eigenvalues
    l0 <= l1 <= l2: 0 on a plane, 1/3 for a blob (Pauly, Gross & Kobbelt 2002)). The normal is
    the eigenvector of l0; neighbours within radius_m (open3d's covariances)."""
    if len(points_m) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_m))
    cloud.estimate_covariances(o3d.geometry.KDTreeSearchParamHybrid(
        radius=radius_m, max_nn=NORMAL_MAX_NEIGHBOURS))
    eigenvalues, vectors = np.linalg.eigh(np.asarray(cloud.covariances))
    normals = vectors[:, :, 0]
    normals[np.einsum("ij,ij->i", normals, points_m) > 0] *= -1  # face the sensor
    return normals, eigenvalues[:, 0] / np.maximum(eigenvalues.sum(axis=1), 1e-300)


# --- helpers -----------------------------------------------------------------------------------


def _checked_poses(clouds_sensor_m, world_from_sensor) -> dict[str, np.ndarray]:
    if set(clouds_sensor_m) != set(world_from_sensor):
        raise ValueError(f"clouds for {sorted(clouds_sensor_m)} but poses for "
                         f"{sorted(world_from_sensor)}")
    for sensor_id, cloud in clouds_sensor_m.items():
        if len(np.shape(cloud)) != 2 or np.shape(cloud)[1] != 3:
            raise ValueError(f"the cloud of {sensor_id} must be (n, 3), got {np.shape(cloud)}")
        if np.shape(world_from_sensor[sensor_id]) != (4, 4):
            raise ValueError(f"world_from_sensor of {sensor_id} must be 4x4, got "
                             f"{np.shape(world_from_sensor[sensor_id])}")
    return {i: np.asarray(pose, dtype=np.float64) for i, pose in world_from_sensor.items()}


def _nearest(points_m, sensor_id, other_id, clouds, poses, max_distance_m):
    """(distance, index) of each point's nearest neighbour on the other sensor's surface;
    inf (and index n) beyond max_distance_m."""
    tree = clouds[other_id].surface.tree
    if tree.n == 0:
        return np.full(len(points_m), np.inf), np.zeros(len(points_m), dtype=np.intp)
    in_other = apply(invert(poses[other_id]) @ poses[sensor_id], points_m)
    return tree.query(in_other, distance_upper_bound=max_distance_m, workers=-1)


def _near_part(cloud: _Cloud, other: _Cloud) -> Surface:
    """A cloud's surface points in the voxels around the other's (a superset of those within
    CROP_FACTOR max_correspondence of it)."""
    inside = np.isin(cloud.surface_keys, _dilated(other.surface_keys))
    return cloud.surface.subset(np.flatnonzero(inside))


def _voxel_keys(points_m: np.ndarray, size_m: float) -> np.ndarray:
    cells = np.floor(points_m / size_m).astype(np.int64) + _KEY_BIAS
    return (cells[:, 0] << 42) + (cells[:, 1] << 21) + cells[:, 2]


def _dilated(keys: np.ndarray) -> np.ndarray:
    """The keys of the occupied voxels and of their 26 neighbours."""
    return np.unique(np.unique(keys)[:, None] + _NEIGHBOUR_OFFSETS[None, :])


def _components(pairs: list[PairRegistration]) -> list[list[str]]:
    """The connected sets of sensors of the pairs (two sensors or more each)."""
    parent: dict[str, str] = {}

    def root(sensor_id: str) -> str:
        while parent.setdefault(sensor_id, sensor_id) != sensor_id:
            sensor_id = parent[sensor_id]
        return sensor_id

    for pair in pairs:
        parent[root(pair.source_id)] = root(pair.target_id)
    groups: dict[str, list[str]] = {}
    for sensor_id in sorted(parent):
        groups.setdefault(root(sensor_id), []).append(sensor_id)
    return list(groups.values())


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2))) if len(values) else float("nan")
