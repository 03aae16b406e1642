"""Foot-passing events: where the ankle trajectories cross along the walking direction (the
paper's Figure 7), timed to a fraction of a frame.

d(t) = along(left ankle) - along(right ankle). A crossing is a change of sign of d, but real
Kinect ankles jitter by a centimetre or two, and near d = 0 that flips the sign back and forth
(the GIST data has such triples, e.g. human3 at 16.14/16.18/16.21 s). So a crossing counts
only when d travels from below -hysteresis_m to above +hysteresis_m (or back); its time is
the zero of a straight line fitted to d over that transition, which spreads the jitter over
all the samples in it. A foot swinging past the other moves about 3-4 m/s relative to it, so a
real transition lasts a frame or two, while jitter never reaches 3 cm on both sides.

Two crossings closer than min_interval_s cancel each other: d went across the band and came
straight back, an excursion of merged or erratic legs (Kinect track entry and exit), not two
passes of the feet. Keeping either one would leave d recorded on the side it had left, and the
next real crossing would repeat a foot (human6_normal2 K6 at 34.39 and 34.66 s when its merged
legs are not rejected). On the 35 normal GIST walks, artefacts rejected, it cancels one pair
(human3_normal3 K1 40.88 and 40.97 s, an erratic track exit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kviz.vocabulary import Side

HYSTERESIS_M = 0.03
# Consecutive crossings are a step apart: 0.35-1.0 s in normal walking, 0.25-0.3 s for the
# short steps of an antalgic gait (GIST human1_antalgic1; 0.246 s fused without clock
# correction). The excursions at the GIST track ends last 0.08-0.19 s (with no artefact
# rejected; 0.09-0.15 s with them rejected).
MIN_INTERVAL_S = 0.2
# Across a longer stretch without both ankles the order of the feet is unknown.
MAX_MISSING_S = 0.3


@dataclass(frozen=True)
class Crossing:
    time_s: float
    swing: Side  # the foot that passes the other
    stance: Side  # the foot on the ground, whose placement this crossing marks
    after_gap: bool = False  # the first crossing after the feet were lost: crossings may be
    # missing before it, so no step may end here


def ankle_crossings(
    times_s: np.ndarray,
    along_left_m: np.ndarray,
    along_right_m: np.ndarray,
    hysteresis_m: float = HYSTERESIS_M,
    min_interval_s: float = MIN_INTERVAL_S,
    max_missing_s: float = MAX_MISSING_S,
) -> list[Crossing]:
    """Crossings of the two ankles along the walking direction, in time order."""
    times_s = np.asarray(times_s, dtype=np.float64)
    d = np.asarray(along_left_m, dtype=np.float64) - np.asarray(along_right_m, dtype=np.float64)
    if d.shape != times_s.shape:
        raise ValueError(f"times {times_s.shape} and ankle series {d.shape} differ in shape")
    crossings: list[Crossing] = []
    state = 0  # -1 below the band, +1 above, 0 unknown
    last_outside = -1  # index of the last sample outside the band on the current side
    last_finite_time = -np.inf
    lost = False  # the feet were out of sight since the last crossing
    for i, value in enumerate(d):
        if not np.isfinite(value):
            continue
        if times_s[i] - last_finite_time > max_missing_s:
            state = 0
            lost = bool(crossings)
        last_finite_time = times_s[i]
        side = 1 if value > hysteresis_m else -1 if value < -hysteresis_m else 0
        if side == 0:
            continue
        if state != 0 and side != state:
            crossing = _crossing(times_s, d, last_outside, i, rising=side > 0, after_gap=lost)
            lost = _add(crossings, crossing, min_interval_s, lost)
        state, last_outside = side, i
    return crossings


def _add(crossings: list[Crossing], crossing: Crossing | None, min_interval_s: float,
         lost: bool) -> bool:
    """Append crossing, or cancel it with the previous one if they are too close; -> whether
    the feet were lost since the last crossing kept."""
    if crossing is None:
        return lost
    if crossings and crossing.time_s - crossings[-1].time_s < min_interval_s:
        return crossings.pop().after_gap
    crossings.append(crossing)
    return False


def _crossing(times_s: np.ndarray, d: np.ndarray, start: int, stop: int,
              rising: bool, after_gap: bool) -> Crossing | None:
    window = slice(start, stop + 1)
    t, y = times_s[window], d[window]
    keep = np.isfinite(y)
    t, y = t[keep], y[keep]
    slope, intercept = np.polyfit(t - t[0], y, 1)
    if slope == 0 or (slope > 0) != rising:
        return None
    time_s = t[0] - intercept / slope
    time_s = float(np.clip(time_s, t[0], t[-1]))
    swing = Side.LEFT if rising else Side.RIGHT
    stance = Side.RIGHT if rising else Side.LEFT
    return Crossing(time_s=time_s, swing=swing, stance=stance, after_gap=after_gap)
