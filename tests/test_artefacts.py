"""The artefact rules on a walker with known truth, and on the real GIST frames they were
found in."""

import numpy as np

from gait.artefacts import artefact_mask, jump_artefacts, merged_legs
from gait.events import ankle_crossings
from gait.extract import GaitExtractor
from gait.walking_frame import walking_frame
from kviz.sensor_reader import read_skeletons
from kviz.vocabulary import Joint
from tests.synthetic_walk import skeleton, walk


def test_a_clean_walk_has_no_artefacts():
    w = walk(step_length_m=0.8, step_time_s=0.5)  # a brisk walker: fast swings
    joints = skeleton(w)
    valid = np.ones(joints.shape[:2], bool)
    assert not artefact_mask(w.times_s, joints, valid).any()


def test_a_track_exit_jump_is_cut_off():
    w = walk()
    joints = skeleton(w)
    joints[-2:, Joint.ANKLE_LEFT, 0] += 0.3  # the last two frames leap 30 cm forward
    joints[40, Joint.HEAD, 2] += 0.5  # and a one-frame spike
    mask = jump_artefacts(w.times_s, joints, np.ones(joints.shape[:2], bool))
    assert mask[-2:, Joint.ANKLE_LEFT].all() and mask[40, Joint.HEAD]
    assert mask.sum() == 3


def test_merged_legs_are_dropped_with_their_leg_joints():
    w = walk()
    joints = skeleton(w)
    joints[10:20, Joint.ANKLE_RIGHT] = joints[10:20, Joint.ANKLE_LEFT] + 0.01
    valid = np.ones(joints.shape[:2], bool)
    assert np.flatnonzero(merged_legs(joints, valid)).tolist() == list(range(10, 20))
    mask = artefact_mask(w.times_s, joints, valid)
    assert mask[10:20, Joint.KNEE_LEFT].all() and not mask[10:20, Joint.HEAD].any()


def test_no_step_is_made_across_a_gap_that_hides_crossings():
    w = walk(step_time_s=0.45, n_steps=12)
    left, right = w.left_ankle_m.copy(), w.right_ankle_m.copy()
    hidden = (w.times_s > w.crossing_times_s[4] - 0.1) & (w.times_s < w.crossing_times_s[5] + 0.3)
    left[hidden] = np.nan
    result = GaitExtractor(exclude_first_left_step=False, exclude_first_right_stride=False
                           ).extract(w.times_s, left, right, walking_frame(w.pelvis_m))
    assert all(abs(s.step_length_m - 0.7) < 0.01 for s in result.steps_)
    after = [c for c in result.crossings_ if c.after_gap]
    assert len(after) == 1 and after[0].time_s > w.crossing_times_s[5]


def test_the_real_track_exit_jump_is_rejected(gist_root, tmp_path):
    """human2_normal4 K1: the left ankle leaps forward in the last frames (about 11.14 s)."""
    from kviz.gist_import import import_walk

    import_walk(gist_root / "human2_normal4", tmp_path / "walk")
    k1 = read_skeletons(tmp_path / "walk" / "K1.rrd")
    valid = np.isfinite(k1.positions_m).all(axis=-1)
    mask = artefact_mask(k1.times_s, k1.positions_m, valid)
    rejected_times = k1.times_s[mask[:, Joint.ANKLE_LEFT]]
    assert rejected_times.size >= 1 and rejected_times.min() > k1.times_s[-4]
    # with the artefact gone, no crossing is left in the last 0.2 s of the track
    keep = valid[:, Joint.ANKLE_LEFT] & ~mask[:, Joint.ANKLE_LEFT]
    frame = walking_frame(k1.positions_m[:, Joint.SPINE_BASE])
    along_left = np.where(keep, frame.along(k1.positions_m[:, Joint.ANKLE_LEFT]), np.nan)
    crossings = ankle_crossings(k1.times_s, along_left,
                                frame.along(k1.positions_m[:, Joint.ANKLE_RIGHT]))
    assert all(c.time_s < k1.times_s[-1] - 0.2 for c in crossings)
