"""The whole spatial calibration of a rig from its sensors' static captures (the paper's six
steps, "Spatial calibration", plus kviz's joint refinement and floor levelling):

1. markers detected in every colour frame (calib.livescan_marker / calib.aruco_marker);
2. their corners lifted to 3D with the depth frames (calib.corners3d);
3. Procrustes per sensor/marker pair: sensor_from_marker (calib.marker_poses);
4. the sensor/marker graph, each sensor chained to the origin marker along its least-variance
   path (calib.marker_graph) - the paper's estimate, stage "path";
5. a joint least-squares fit over every observation (calib.joint_refinement), stage "joint";
6. multi-way point-to-plane ICP of the sensors' clouds (calib.icp), stage "icp";
7. the world frame: the origin marker and the floor fitted to the merged clouds
   (calib.world_frame, calib.floor).

Every stage's poses are given in the final world frame, so that they can be compared.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from calib import rigid
from calib.clouds import sensor_cloud_m
from calib.corners3d import CornerLiftError, LiftedCorners, SensorCameras, lift_corners
from calib.floor import FloorFit, fit_floor
from calib.icp import MultiwayIcp
from calib.joint_refinement import JointRefinement, refine_jointly
from calib.marker_graph import ChainedPose, build_graph, chain_poses
from calib.marker_model import ImageDetections, aruco_model_corners_m, livescan_model_corners_m
from calib.marker_poses import MarkerObservation, observation_problem, observe_marker
from calib.marker_tracking import detect_through_capture
from calib.world_frame import WORLD_FROM_ORIGIN_MARKER, floor_in_frame, floor_world_from_marker

STAGES = ("path", "joint", "icp")
CLOUD_STRIDE = 2  # every second depth row and column: ICP downsamples to voxels anyway
# How firmly the markers hold each sensor against ICP (calib.icp.MultiwayIcp's prior). A 3-s
# capture's 90 depth frames put the sensors within 4 mm and 0.06° of the truth on eight
# simulated rigs, better than ICP on floor-dominated overlap does, so the prior is five times
# MultiwayIcp's default (tuned with bench/calibration_accuracy.py: at 0.5 mm / 0.02° ICP still
# worsened the median by up to 2 mm).
MARKER_PRIOR_SIGMA_M = 0.0002
MARKER_PRIOR_SIGMA_DEG = 0.01
# With markers that good, an ICP pair far outside its own information and that prior has gone
# wrong (on avenue 5, three of eleven pairs were 35-67 mm off the truth along nearly free
# directions, and ICP worsened the joint fit's median 0.51 -> 1.30 mm; without them 0.83).
ICP_CONSISTENCY_QUANTILE = 0.999


class CalibrationError(ValueError):
    """A calibration that cannot be made; the message names the sensors and the fault."""


@dataclass(frozen=True)
class TargetSpec:
    kind: str = "livescan3d"  # or "aruco"
    size_m: float = 0.30  # LiveScan3D: the banner's width; ArUco: the black square's side
    origin_marker: int = 1
    aruco_dictionary: str = "DICT_4X4_50"

    def model_corners_m(self) -> np.ndarray:
        if self.kind == "livescan3d":
            return livescan_model_corners_m(self.size_m)
        if self.kind == "aruco":
            return aruco_model_corners_m(self.size_m)
        raise ValueError(f"unknown target kind {self.kind!r} (livescan3d or aruco)")


@dataclass(frozen=True)
class SensorCapture:
    """One sensor's static capture: its marker detections per colour frame (see
    RigCalibration.detect; colour frames are large, so they are not kept) and depth frames."""
    sensor_id: str
    cameras: SensorCameras
    detections: tuple[ImageDetections, ...]  # one per colour frame
    depth_frames_mm: np.ndarray  # (m, 424, 512) uint16


@dataclass
class StageErrors:
    """Per-sensor differences between two sets of poses (m, degrees)."""
    position_m: dict[str, float] = field(default_factory=dict)
    rotation_deg: dict[str, float] = field(default_factory=dict)


class RigCalibration:
    """`calibrate(captures)` sets detections_, cameras_, notes_, unused_, observations_,
    graph_, chained_, joint_, icp_, clouds_sensor_m_, floor_, stages_ ({stage: {sensor:
    world_from_sensor}}), world_from_sensor_, world_from_marker_ and world_from_origin_
    (world_from_marker of the origin marker)."""

    def __init__(self, target: TargetSpec = TargetSpec(), detector=None,
                 icp: MultiwayIcp | None = None):
        self.target = target
        self.detector = detector if detector is not None else _default_detector(target)
        self.icp = icp if icp is not None else MultiwayIcp(
            marker_sigma_m=MARKER_PRIOR_SIGMA_M, marker_sigma_deg=MARKER_PRIOR_SIGMA_DEG,
            consistency_quantile=ICP_CONSISTENCY_QUANTILE)

    def detect(self, color_frames) -> tuple[ImageDetections, ...]:
        """Markers in each (1080, 1920, 3) BGR frame."""
        return detect_through_capture(self.detector, color_frames)

    def calibrate(self, captures: list[SensorCapture]) -> RigCalibration:
        if not captures:
            raise CalibrationError("no sensor captures to calibrate")
        self.sensor_ids_ = [c.sensor_id for c in captures]
        self.notes_: list[str] = []
        self.unused_: dict[str, list[str]] = {}
        self.detections_ = {c.sensor_id: c.detections for c in captures}
        self.cameras_ = {c.sensor_id: c.cameras for c in captures}
        self._note_detection_problems()
        self.observations_ = self._observe(captures)
        self.graph_ = build_graph(self.observations_, self.sensor_ids_)
        self._check_every_sensor_sees_a_marker(captures)
        try:
            self.chained_: dict[str, ChainedPose] = chain_poses(self.graph_,
                                                                self.target.origin_marker)
        except ValueError as error:
            raise CalibrationError(str(error)) from None
        self.joint_: JointRefinement = refine_jointly(
            self.observations_, {n: p.origin_from_node for n, p in self.chained_.items()},
            self.target.origin_marker)
        origin_from_sensor_joint = {s: self.joint_.origin_from_node[s] for s in self.sensor_ids_}
        clouds = {c.sensor_id: sensor_cloud_m(c.depth_frames_mm, c.cameras.depth, CLOUD_STRIDE)
                  for c in captures}
        self.clouds_sensor_m_ = clouds
        self.icp_ = self.icp.refine(clouds, origin_from_sensor_joint)
        origin_from_sensor_icp = {s: r.world_from_sensor for s, r in self.icp_.results_.items()}
        self.floor_, self.world_from_origin_ = self._world_frame(clouds, origin_from_sensor_icp)
        staged = {
            "path": {s: self.chained_[s].origin_from_node for s in self.sensor_ids_},
            "joint": origin_from_sensor_joint,
            "icp": origin_from_sensor_icp,
        }
        self.origin_stages_ = staged
        self.stages_ = {stage: {s: self.world_from_origin_ @ pose for s, pose in poses.items()}
                        for stage, poses in staged.items()}
        self.world_from_sensor_ = self.stages_["icp"]
        self.world_from_marker_ = {
            int(node[1:]): self.world_from_origin_ @ pose
            for node, pose in self.joint_.origin_from_node.items() if node.startswith("M")}
        return self

    # --- steps ------------------------------------------------------------------------------

    def _observe(self, captures: list[SensorCapture]) -> list[MarkerObservation]:
        observations = []
        model = self.target.model_corners_m()
        for capture in captures:
            for marker_id, corners in self._corners_per_marker(capture.sensor_id).items():
                try:
                    lifted: LiftedCorners = lift_corners(corners, capture.depth_frames_mm,
                                                         capture.cameras)
                except CornerLiftError as error:
                    self._note_unused(capture.sensor_id, marker_id, str(error))
                    continue
                if lifted.n_frames_off:
                    self.notes_.append(
                        f"{capture.sensor_id}: marker {marker_id}: {lifted.n_frames_off} of "
                        f"{lifted.n_frames + lifted.n_frames_off} frames' corners lay off the "
                        "others' (another edge found) and were left out")
                observation = observe_marker(capture.sensor_id, marker_id, lifted, model,
                                             self.target.size_m)
                problem = observation_problem(observation, self.target.size_m)
                if problem:
                    self._note_unused(capture.sensor_id, marker_id, problem)
                else:
                    observations.append(observation)
        return observations

    def _note_unused(self, sensor_id: str, marker_id: int, why: str) -> None:
        self.unused_.setdefault(sensor_id, []).append(f"marker {marker_id}: {why}")
        self.notes_.append(f"{sensor_id}: marker {marker_id} not used: {why}")

    def _corners_per_marker(self, sensor_id: str) -> dict[int, np.ndarray]:
        """{marker id: (n_frames, n_corners, 2)}, NaN where a frame lacks the marker."""
        per_frame: list[ImageDetections] = self.detections_[sensor_id]
        n_corners = len(self.target.model_corners_m())
        ids = sorted({d.marker_id for frame in per_frame for d in frame.detections})
        corners = {i: np.full((len(per_frame), n_corners, 2), np.nan) for i in ids}
        for k, frame in enumerate(per_frame):
            for detection in frame.detections:
                corners[detection.marker_id][k] = detection.corners_px
        return corners

    def _note_detection_problems(self) -> None:
        for sensor_id, frames in self.detections_.items():
            duplicated = sorted({i for f in frames for i in f.duplicate_ids})
            if duplicated:
                self.notes_.append(f"{sensor_id}: marker id(s) {duplicated} seen twice in one "
                                   "frame: those detections were dropped")
            mirrored = sorted({d.marker_id for f in frames for d in f.detections if d.mirrored})
            if mirrored:
                self.notes_.append(f"{sensor_id}: marker(s) {mirrored} are mirrored prints "
                                   "(read mirrored; the outline is symmetric, so poses hold)")

    def _check_every_sensor_sees_a_marker(self, captures: list[SensorCapture]) -> None:
        for capture in captures:
            if self.graph_.degree(capture.sensor_id) == 0:
                seen = {d.marker_id for f in self.detections_[capture.sensor_id]
                        for d in f.detections}
                why = ("no marker usable (" + "; ".join(self.unused_[capture.sensor_id]) + ")"
                       if seen else f"no marker detected in its {len(capture.detections)} "
                                    "colour frames")
                raise CalibrationError(f"{capture.sensor_id}: {why}"
                                       + _rejections_note(capture.detections))

    def _world_frame(self, clouds: dict[str, np.ndarray],
                     origin_from_sensor: dict[str, np.ndarray]) -> tuple[FloorFit, np.ndarray]:
        """The floor fitted to the merged cloud in the marker-stage world, then the world."""
        merged = np.concatenate([
            rigid.apply(WORLD_FROM_ORIGIN_MARKER @ origin_from_sensor[s], cloud)
            for s, cloud in clouds.items()])
        floor = fit_floor(merged)  # n . p + offset = 0
        normal_marker, offset_marker = floor_in_frame(
            rigid.invert(WORLD_FROM_ORIGIN_MARKER), floor.normal, -floor.offset_m)
        return floor, floor_world_from_marker(normal_marker, offset_marker)


def _rejections_note(frames: tuple[ImageDetections, ...]) -> str:
    """'; candidates rejected: <reason> in k of n frames, ...' (a marker the detector found
    but refused, e.g. cut off by the image border, is often why a sensor has none), or ''."""
    frames_with = Counter(reason for frame in frames
                          for reason in {r.reason for r in frame.rejected})
    if not frames_with:
        return ""
    return "; candidates rejected: " + ", ".join(
        f"{reason} in {k} of {len(frames)} frames" for reason, k in frames_with.most_common(3))


def _default_detector(target: TargetSpec):
    if target.kind == "livescan3d":
        from calib.livescan_marker import LiveScanDetector
        return LiveScanDetector()
    if target.kind == "aruco":
        from calib.aruco_marker import ArucoDetector
        return ArucoDetector(target.aruco_dictionary)
    raise ValueError(f"unknown target kind {target.kind!r} (livescan3d or aruco)")


def pose_errors(estimated: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> StageErrors:
    errors = StageErrors()
    for sensor_id, pose in estimated.items():
        position, rotation = rigid.pose_difference(pose, truth[sensor_id])
        errors.position_m[sensor_id] = position
        errors.rotation_deg[sensor_id] = rotation
    return errors


