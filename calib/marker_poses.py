"""One sensor's view of one marker: the rigid Procrustes fit of the marker's model corners to
its 3D corners, sensor_from_marker, with its residual and an uncertainty for the graph.

    sensor_from_marker = argmin_T sum_i |T c_i - p_i|^2   (c_i model corners in the marker
                                                           frame, p_i lifted corners)

The print size is given (a kviz choice: LiveScan3D's model has unit size, so the size must be
known); the size the 3D corners measure is reported. `observation_problem` says why an
observation should not be used: a print measuring more than SIZE_TOLERANCE off the configured
size (a wrong size setting, a wrong print, or corners lifted onto another surface) or a
Procrustes residual above MAX_RMSE_M (the corners do not form the print's shape).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib import rigid
from calib.corners3d import LiftedCorners

SIZE_TOLERANCE = 0.05
MAX_RMSE_M = 0.005  # lifted corners are good to about a millimetre (tests/test_calibration.py)
MIN_CORNER_SD_M = 0.0005  # the uncertainty model's floor: no corner is better than 0.5 mm


@dataclass(frozen=True)
class MarkerObservation:
    sensor_id: str
    marker_id: int
    sensor_from_marker: np.ndarray  # 4x4
    corners_sensor_m: np.ndarray  # (n, 3) lifted corners
    model_corners_m: np.ndarray  # (n, 3) in the marker frame
    rmse_m: float  # Procrustes residual, RMS over corners
    measured_size_m: float  # the print size the 3D corners measure
    distance_m: float  # from the depth camera to the marker's centre
    corner_sd_m: float  # estimated SD of one corner coordinate
    uncertainty_m: float  # estimated position error this edge adds at the far end of a hop
    lifted: LiftedCorners

    @property
    def node_ids(self) -> tuple[str, str]:
        return self.sensor_id, marker_node(self.marker_id)


def marker_node(marker_id: int) -> str:
    """The graph node of a marker ("M1"); sensors are their own ids ("K1")."""
    return f"M{marker_id}"


def observe_marker(sensor_id: str, marker_id: int, lifted: LiftedCorners,
                   model_corners_m: np.ndarray, size_m: float) -> MarkerObservation:
    corners = lifted.corners_sensor_m
    sensor_from_marker, rmse_m = rigid.kabsch(model_corners_m, corners)
    measured_size_m = size_m * _gyration_radius(corners) / _gyration_radius(model_corners_m)
    n = len(corners)
    # Six pose parameters from 3n coordinates leave 3n - 6 degrees of freedom in the residual.
    corner_sd_m = max(rmse_m * np.sqrt(3 * n / (3 * n - 6)) / np.sqrt(3), MIN_CORNER_SD_M)
    distance_m = float(np.linalg.norm(sensor_from_marker[:3, 3]))
    return MarkerObservation(
        sensor_id=sensor_id, marker_id=marker_id, sensor_from_marker=sensor_from_marker,
        corners_sensor_m=corners, model_corners_m=np.asarray(model_corners_m, float),
        rmse_m=rmse_m, measured_size_m=float(measured_size_m), distance_m=distance_m,
        corner_sd_m=float(corner_sd_m),
        uncertainty_m=hop_uncertainty_m(corner_sd_m, n, _gyration_radius(model_corners_m),
                                        distance_m),
        lifted=lifted,
    )


def corner_residuals_m(observation: MarkerObservation, frame_from_sensor: np.ndarray,
                       frame_from_marker: np.ndarray) -> np.ndarray:
    """(n, 3): where the sensor puts the lifted corners minus where the marker's pose puts its
    model corners, both in one frame."""
    return (rigid.apply(frame_from_sensor, observation.corners_sensor_m)
            - rigid.apply(frame_from_marker, observation.model_corners_m))


def corner_rmse_m(observation: MarkerObservation, frame_from_sensor: np.ndarray,
                  frame_from_marker: np.ndarray) -> float:
    residual = corner_residuals_m(observation, frame_from_sensor, frame_from_marker)
    return float(np.sqrt((residual**2).sum(axis=1).mean()))


def observation_problem(observation: MarkerObservation, size_m: float) -> str | None:
    """Why an observation cannot be trusted, in one line, or None."""
    if abs(observation.measured_size_m / size_m - 1.0) > SIZE_TOLERANCE:
        return (f"its 3D corners measure a {observation.measured_size_m:.3f}-m print, "
                f"the configured size is {size_m:.3f} m")
    if observation.rmse_m > MAX_RMSE_M:
        return (f"its 3D corners fit the print's shape only to {observation.rmse_m * 1000:.1f} "
                f"mm RMS (limit {MAX_RMSE_M * 1000:.0f} mm)")
    return None


def hop_uncertainty_m(corner_sd_m: float, n_corners: int, gyration_radius_m: float,
                      lever_m: float) -> float:
    """First-order SD of where a hop puts its far end: the fit's translation SD
    sigma / sqrt(n) plus its rotation SD sigma / (r_g sqrt(n)) times the lever arm."""
    translation_sd = corner_sd_m / np.sqrt(n_corners)
    rotation_sd_rad = corner_sd_m / (gyration_radius_m * np.sqrt(n_corners))
    return float(np.hypot(translation_sd, rotation_sd_rad * lever_m))


def _gyration_radius(points_m: np.ndarray) -> float:
    centred = points_m - points_m.mean(axis=0)
    return float(np.sqrt((centred**2).sum(axis=1).mean()))
