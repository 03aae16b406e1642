"""Kinect tracking artefacts that real recordings have and a joint's tracking state does not
flag, found on the GIST six-Kinect data (shared/data/kinect2-gist):

- Jumps: as a sensor loses the walker, the last one or two frames of an ankle leap 0.25-0.37 m
  forward (7-11 m/s; human2_normal4 K1 at 11.14 s). No joint of a walking person moves that
  fast: foot speed peaks at about 4-5 m/s in mid-swing. A stretch of samples that is cut off
  from the rest of its joint's track by such jumps, and is short, is an artefact.
- Merged legs: as a sensor acquires the walker it may fit both legs onto one for up to 0.5 s
  (both ankles within about 3 cm; human3_normal4 K6 62.11-62.45 s). Walking ankles pass each
  other a step width apart (5-20 cm), so ankles closer than 4 cm are not two ankles.

Both return masks of samples to treat as missing; the caller decides what to do with them.
"""

from __future__ import annotations

import itertools

import numpy as np

from kviz.vocabulary import Joint

MAX_JOINT_SPEED_M_S = 7.0
MIN_SEGMENT_S = 0.15
MIN_ANKLE_DISTANCE_M = 0.04
LEG_JOINTS = (Joint.KNEE_LEFT, Joint.ANKLE_LEFT, Joint.FOOT_LEFT,
              Joint.KNEE_RIGHT, Joint.ANKLE_RIGHT, Joint.FOOT_RIGHT)


def jump_artefacts(times_s: np.ndarray, positions_m: np.ndarray, valid: np.ndarray,
                   max_speed_m_s: float = MAX_JOINT_SPEED_M_S,
                   min_segment_s: float = MIN_SEGMENT_S) -> np.ndarray:
    """(n,), (n, J, 3), (n, J) -> (n, J) True where a sample belongs to a short stretch that
    impossible jumps cut off from the rest of its joint's track."""
    times_s = np.asarray(times_s, dtype=np.float64)
    artefact = np.zeros(valid.shape, dtype=bool)
    for joint in range(valid.shape[1]):
        rows = np.flatnonzero(valid[:, joint])
        if rows.size < 2:
            continue
        xyz = positions_m[rows, joint]
        speed = np.linalg.norm(np.diff(xyz, axis=0), axis=1) / np.diff(times_s[rows])
        cuts = np.flatnonzero(speed > max_speed_m_s) + 1
        if cuts.size == 0:
            continue
        bounds = np.concatenate([[0], cuts, [rows.size]])
        for start, stop in itertools.pairwise(bounds):
            span_s = times_s[rows[stop - 1]] - times_s[rows[start]]
            if span_s < min_segment_s:
                artefact[rows[start:stop], joint] = True
    return artefact


def merged_legs(positions_m: np.ndarray, valid: np.ndarray,
                min_ankle_distance_m: float = MIN_ANKLE_DISTANCE_M) -> np.ndarray:
    """(n, 25, 3), (n, 25) -> (n,) True where both ankles are present and nearly coincide."""
    both = valid[:, Joint.ANKLE_LEFT] & valid[:, Joint.ANKLE_RIGHT]
    distance = np.linalg.norm(positions_m[:, Joint.ANKLE_LEFT] - positions_m[:, Joint.ANKLE_RIGHT],
                              axis=-1)
    return both & (distance < min_ankle_distance_m)


def artefact_mask(times_s: np.ndarray, positions_m: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(n, 25) True for every sample either rule rejects (merged legs: all leg joints)."""
    mask = jump_artefacts(times_s, positions_m, valid)
    merged = merged_legs(positions_m, valid)
    for joint in LEG_JOINTS:
        mask[:, joint] |= merged
    return mask
