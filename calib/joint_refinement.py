"""Joint least-squares refinement of every sensor and marker pose over all sensor/marker
observations - beyond the paper, which keeps one path per sensor and ignores the rest.

Unknowns: origin_from_sensor for every sensor, origin_from_marker for every marker but the
origin (fixed at identity). For each observation (sensor s, marker m) and corner i,

    r_smi = (origin_from_sensor_s p_smi - origin_from_marker_m c_mi) / sigma_sm

with p the lifted corners, c the model corners and sigma_sm the observation's corner SD;
minimised with scipy's trust-region least squares and a Huber loss (a bad observation pulls
linearly, not quadratically), started from the chained path poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from calib import rigid
from calib.marker_poses import (
    MarkerObservation,
    corner_residuals_m,
    corner_rmse_m,
    marker_node,
)

HUBER_SCALE = 3.0  # in units of sigma


@dataclass(frozen=True)
class JointRefinement:
    origin_from_node: dict[str, np.ndarray]  # every sensor and marker node
    edge_rmse_m: dict[tuple[str, str], float]  # (sensor, marker node) -> corner RMS after
    cost_before: float
    cost_after: float


def refine_jointly(observations: list[MarkerObservation],
                   initial_origin_from_node: dict[str, np.ndarray],
                   origin_marker: int) -> JointRefinement:
    origin = marker_node(origin_marker)
    free = sorted({n for o in observations for n in o.node_ids} - {origin})
    index = {node: k for k, node in enumerate(free)}
    start = np.concatenate([rigid.to_vector(initial_origin_from_node[n]) for n in free])

    def poses(vector: np.ndarray) -> dict[str, np.ndarray]:
        found = {node: rigid.from_vector(vector[6 * k:6 * k + 6]) for node, k in index.items()}
        found[origin] = np.eye(4)
        return found

    def residuals(vector: np.ndarray) -> np.ndarray:
        pose = poses(vector)
        parts = [_corner_residuals(o, pose) / o.corner_sd_m for o in observations]
        return np.concatenate(parts).ravel()

    solution = least_squares(residuals, start, loss="huber", f_scale=HUBER_SCALE,
                             x_scale="jac", method="trf")
    refined = poses(solution.x)
    edge_rmse = {o.node_ids: corner_rmse_m(o, refined[o.sensor_id], refined[o.node_ids[1]])
                 for o in observations}
    return JointRefinement(refined, edge_rmse, float(np.sum(residuals(start)**2)),
                           float(np.sum(residuals(solution.x)**2)))


def _corner_residuals(observation: MarkerObservation, pose: dict[str, np.ndarray]) -> np.ndarray:
    sensor, marker = observation.node_ids
    return corner_residuals_m(observation, pose[sensor], pose[marker])
