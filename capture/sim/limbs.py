"""Knees and arms of the walking body: two-link inverse kinematics from hip to ankle, and arms
swinging against the legs from the shoulders (docs/simulator-body.md)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capture.sim.anthropometry import Anthropometry

ARM_SWING_DEG = 15.0  # (assumed) shoulder flexion either side of its mean
ARM_MEAN_FLEXION_DEG = -3.0  # (assumed)
ARM_ABDUCTION_DEG = 6.0  # (assumed) so that the hands pass clear of the hips
ELBOW_FLEXION_DEG = (20.0, 8.0)  # (assumed) mean and swing, in phase with the shoulder
THUMB_ANGLE_DEG = 40.0  # (assumed) off the hand's axis, forward
HAND_JOINT_ALONG_HAND = 0.35  # (assumed) the Kinect hand joint, mid-palm


def knee_ik(hip_m: np.ndarray, ankle_m: np.ndarray, forward: np.ndarray, thigh_m: float,
            shank_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) knee joint centres bending forward in the plane of hip, ankle and the foot's
    forward direction, and (n, 3) that plane's normal pointing to the walker's left. The
    hip-ankle distance must not exceed thigh + shank."""
    reach = ankle_m - hip_m
    distance = np.linalg.norm(reach, axis=1, keepdims=True)
    down = reach / distance
    bend = forward - (down @ forward)[:, None] * down
    bend /= np.linalg.norm(bend, axis=1, keepdims=True)
    along = (thigh_m**2 - shank_m**2 + distance**2) / (2 * distance)
    out = np.sqrt(np.maximum(thigh_m**2 - along**2, 0.0))
    left = np.cross(bend, down)
    return hip_m + along * down + out * bend, left / np.linalg.norm(left, axis=1, keepdims=True)


@dataclass(frozen=True)
class Arm:
    elbow_m: np.ndarray  # (n, 3)
    wrist_m: np.ndarray
    hand_m: np.ndarray  # the Kinect hand joint
    hand_tip_m: np.ndarray
    thumb_m: np.ndarray


def arm(shoulder_m: np.ndarray, thorax: np.ndarray, swing: np.ndarray, sign: float,
        body: Anthropometry) -> Arm:
    """One arm from its shoulder. thorax (n, 3, 3); swing (n,) from -1 (back) to 1 (forward),
    scaled by the walking envelope; sign +1 for the left arm, -1 for the right."""
    flexion = np.radians(ARM_MEAN_FLEXION_DEG + ARM_SWING_DEG * swing)
    elbow_flexion = np.radians(ELBOW_FLEXION_DEG[0] + ELBOW_FLEXION_DEG[1] * swing)
    upper = _hanging(thorax, flexion, sign)
    fore = _hanging(thorax, flexion + elbow_flexion, sign)
    elbow = shoulder_m + body.upper_arm_m * upper
    wrist = elbow + body.forearm_m * fore
    ahead = thorax[:, :, 0] - np.sum(thorax[:, :, 0] * fore, axis=1, keepdims=True) * fore
    ahead /= np.linalg.norm(ahead, axis=1, keepdims=True)
    angle = np.radians(THUMB_ANGLE_DEG)
    thumb = np.cos(angle) * fore + np.sin(angle) * ahead
    return Arm(
        elbow_m=elbow, wrist_m=wrist,
        hand_m=wrist + HAND_JOINT_ALONG_HAND * body.hand_m * fore,
        hand_tip_m=wrist + body.hand_m * fore,
        thumb_m=wrist + 0.5 * body.hand_m * thumb,
    )


def _hanging(thorax: np.ndarray, flexion_rad: np.ndarray, sign: float) -> np.ndarray:
    """(n, 3) unit: down from the shoulder, abducted a little, swung forward by flexion."""
    abduction = np.radians(ARM_ABDUCTION_DEG)
    local = np.stack([np.cos(abduction) * np.sin(flexion_rad),
                      np.full_like(flexion_rad, sign * np.sin(abduction)),
                      -np.cos(abduction) * np.cos(flexion_rad)], axis=1)
    return np.einsum("nij,nj->ni", thorax, local)
