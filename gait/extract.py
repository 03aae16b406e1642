"""From ankle trajectories to steps: crossings, placements, step parameters, walking speed.
The same extraction runs on fused Kinect skeletons and on mocap ankle markers."""

from __future__ import annotations

import numpy as np

from gait.events import HYSTERESIS_M, MIN_INTERVAL_S, Crossing, ankle_crossings
from gait.steps import (
    FootPlacement,
    PlacementRule,
    Step,
    foot_placements,
    steps_from_placements,
    walking_speed_m_s,
)
from gait.walking_frame import WalkingFrame


class GaitExtractor:
    """Parameters here; `extract(...)` fills crossings_, placements_, steps_, walking_speed_m_s_."""

    def __init__(
        self,
        hysteresis_m: float = HYSTERESIS_M,
        min_interval_s: float = MIN_INTERVAL_S,
        exclude_first_left_step: bool = True,
        exclude_first_right_stride: bool = True,
        placement: PlacementRule = PlacementRule.STANCE_MEDIAN,
    ):
        self.placement = PlacementRule(placement)
        self.hysteresis_m = hysteresis_m
        self.min_interval_s = min_interval_s
        self.exclude_first_left_step = exclude_first_left_step
        self.exclude_first_right_stride = exclude_first_right_stride

    def extract(
        self,
        times_s: np.ndarray,
        left_ankle_m: np.ndarray,
        right_ankle_m: np.ndarray,
        frame: WalkingFrame,
    ) -> GaitExtractor:
        """times_s (n,), ankles (n, 3) in the world frame, NaN where missing."""
        times_s = np.asarray(times_s, dtype=np.float64)
        for name, ankle in (("left_ankle_m", left_ankle_m), ("right_ankle_m", right_ankle_m)):
            if np.shape(ankle) != (times_s.shape[0], 3):
                raise ValueError(f"{name} must have shape ({times_s.shape[0]}, 3), "
                                 f"got {np.shape(ankle)}")
        self.crossings_: list[Crossing] = ankle_crossings(
            times_s, frame.along(left_ankle_m), frame.along(right_ankle_m),
            hysteresis_m=self.hysteresis_m, min_interval_s=self.min_interval_s,
        )
        self.placements_: list[FootPlacement] = foot_placements(
            self.crossings_, times_s, left_ankle_m, right_ankle_m, self.placement
        )
        self.steps_: list[Step] = steps_from_placements(
            self.placements_, frame,
            exclude_first_left_step=self.exclude_first_left_step,
            exclude_first_right_stride=self.exclude_first_right_stride,
        )
        self.walking_speed_m_s_ = walking_speed_m_s(self.steps_)
        return self
