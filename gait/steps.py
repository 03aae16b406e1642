"""Foot placements and step parameters (the paper, "Analyzed gait features" and Figure 6).

A crossing is mid-swing of one foot and so mid-stance of the other: the stance foot's
placement is the median of its ankle position over its stance, approximated by the window
from halfway back to the previous crossing to halfway on to the next one (in a gait cycle of
crossings at about 30% and 80%, that is 5-55%, inside the 0-60% stance).

Placements P_0, P_1, ... alternate feet. Step k joins P_{k-1} to P_k and belongs to the foot
placed last (P_k's):
    step length  = (P_k - P_{k-1}) . progression
    step width   = |(P_k - P_{k-1}) . lateral|
    step time    = t_k - t_{k-1}
    stride length = (P_k - P_{k-2}) . progression  (same foot)
The first left step and the first right stride are left out (the acceleration phase; subjects
start with the left foot). Walking speed = sum of step lengths / sum of step times.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from gait.events import Crossing
from gait.walking_frame import WalkingFrame
from kviz.vocabulary import Side

# A step longer than this in time means a placement was missed (a gap, or out of view).
MAX_STEP_TIME_S = 1.5


class PlacementRule(enum.StrEnum):
    """Where a foot is placed: kviz's median of its ankle over the stance window, or the
    paper's ankle position at the crossing instant ("the lateral distance between the feet,
    at the time of a foot placement")."""
    STANCE_MEDIAN = "stance_median"
    AT_CROSSING = "at_crossing"


@dataclass(frozen=True)
class FootPlacement:
    side: Side
    time_s: float
    position_m: np.ndarray  # (3,) world frame, NaN if the ankle was missing
    after_gap: bool = False  # placements may be missing just before this one


@dataclass(frozen=True)
class Step:
    side: Side
    index: int  # 1-based, per side
    t_s: float
    step_length_m: float
    step_width_m: float
    step_time_s: float
    stride_length_m: float  # NaN where undefined


def foot_placements(
    crossings: list[Crossing],
    times_s: np.ndarray,
    left_ankle_m: np.ndarray,
    right_ankle_m: np.ndarray,
    rule: PlacementRule = PlacementRule.STANCE_MEDIAN,
) -> list[FootPlacement]:
    """One placement per crossing, of the stance foot: its median ankle position over the
    stance window around the crossing, or (AT_CROSSING) its position interpolated at the
    crossing instant."""
    times_s = np.asarray(times_s, dtype=np.float64)
    event_times = np.array([c.time_s for c in crossings])
    typical_half_step = 0.5 * float(np.median(np.diff(event_times))) if len(crossings) > 1 else 0.3
    placements = []
    for k, crossing in enumerate(crossings):
        before = event_times[k] - event_times[k - 1] if k > 0 else 2 * typical_half_step
        after = event_times[k + 1] - event_times[k] if k + 1 < len(crossings) else (
            2 * typical_half_step)
        window = (times_s >= crossing.time_s - min(before, MAX_STEP_TIME_S) / 2) & (
            times_s <= crossing.time_s + min(after, MAX_STEP_TIME_S) / 2)
        ankle = left_ankle_m if crossing.stance is Side.LEFT else right_ankle_m
        if rule is PlacementRule.AT_CROSSING:
            placements.append(FootPlacement(crossing.stance, crossing.time_s,
                                            _at_instant(times_s, ankle, crossing.time_s),
                                            crossing.after_gap))
            continue
        samples = ankle[window]
        samples = samples[np.isfinite(samples).all(axis=1)]
        position = np.median(samples, axis=0) if len(samples) else np.full(3, np.nan)
        placements.append(FootPlacement(crossing.stance, crossing.time_s, position,
                                        crossing.after_gap))
    return placements


def _at_instant(times_s: np.ndarray, positions_m: np.ndarray, time_s: float) -> np.ndarray:
    """(3,) linear interpolation at one instant; NaN where a neighbour is missing."""
    k = int(np.searchsorted(times_s, time_s))
    if k == 0 or k >= len(times_s):
        return np.full(3, np.nan)
    fraction = (time_s - times_s[k - 1]) / (times_s[k] - times_s[k - 1])
    return (1 - fraction) * positions_m[k - 1] + fraction * positions_m[k]


def steps_from_placements(
    placements: list[FootPlacement],
    frame: WalkingFrame,
    exclude_first_left_step: bool = True,
    exclude_first_right_stride: bool = True,
) -> list[Step]:
    steps: list[Step] = []
    counts = {Side.LEFT: 0, Side.RIGHT: 0}
    first_left_dropped = not exclude_first_left_step
    first_right_stride_dropped = not exclude_first_right_stride
    for k in range(1, len(placements)):
        current, previous = placements[k], placements[k - 1]
        step_time_s = current.time_s - previous.time_s
        if current.side == previous.side or step_time_s > MAX_STEP_TIME_S or current.after_gap:
            continue  # a placement in between may be missing: no step here
        delta = current.position_m - previous.position_m
        stride = np.nan
        if k >= 2 and placements[k - 2].side == current.side and not previous.after_gap and (
            current.time_s - placements[k - 2].time_s <= 2 * MAX_STEP_TIME_S
        ):
            stride = float((current.position_m - placements[k - 2].position_m) @ frame.progression)
        if current.side is Side.LEFT and not first_left_dropped:
            first_left_dropped = True
            continue
        if current.side is Side.RIGHT and np.isfinite(stride) and not first_right_stride_dropped:
            first_right_stride_dropped = True
            stride = np.nan
        counts[current.side] += 1
        steps.append(Step(
            side=current.side,
            index=counts[current.side],
            t_s=current.time_s,
            step_length_m=float(delta @ frame.progression),
            step_width_m=float(abs(delta @ frame.lateral)),
            step_time_s=float(step_time_s),
            stride_length_m=stride,
        ))
    return steps


def walking_speed_m_s(steps: list[Step]) -> float:
    lengths = np.array([s.step_length_m for s in steps])
    times = np.array([s.step_time_s for s in steps])
    use = np.isfinite(lengths) & np.isfinite(times)
    if not use.any():
        return float("nan")
    return float(lengths[use].sum() / times[use].sum())
