"""Motion from a real mocap trial: a Plug-in Gait walk (C3D or TRC) as the 25 Kinect joints,
limb capsules, the file's own markers, true placements and its annotated events, for the
simulator (docs/simulator-body.md, "Motion from a real mocap trial", lists every rule and figure).

`SubjectSpec.motion` names the file: a relative path is looked up in the current folder, then in
`$KVIZ_SHARED_DATA/mocap` (default `<project>/../shared/data/mocap`). The walk is turned and moved
(world_from_lab) so that it goes along +X, the walker's left +Y, Z up, SpineBase starting at
x = recordings.start_x_m and about y = 0; markers are gap-filled and low-passed as gait.reference
does, and resampled to rate_hz on the true clock from t = 0 (file time = t + file_time_offset_s).

A real trial holds 2-4 s and 2-4 m: the body walks only what the trial holds, never looped or
extrapolated, so it is usually shorter than recordings.walk_length_m (a longer trial is cut where
the pelvis has covered walk_length_m). rng is not used: the motion is the file's.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from capture.sim.anthropometry import (
    CHIN_HEIGHT,
    KNEE_WIDTH,
    SHOULDER_HEIGHT,
    Anthropometry,
    anthropometry,
)
from capture.sim.anthropometry import SPINE_BASE_ABOVE_HIPS as SPINE_BASE_ABOVE_HIPS_OF_HEIGHT
from capture.sim.body import (
    FOOT_JOINT_ALONG_BALL,
    PIG_LABELS,
    TrueGaitEvent,
    WalkingBody,
    _arm_joints,
    _side_joints,
    _trunk_joints,
)
from capture.sim.limbs import HAND_JOINT_ALONG_HAND, THUMB_ANGLE_DEG
from capture.sim.model import Capsules, FootPlacementTruth
from capture.sim.pelvis import thorax_rotation
from capture.sim.scenario import RecordingsSpec, SubjectSpec
from gait.events import ankle_crossings
from gait.mocap import MarkerLabels, MocapTrial, read_mocap
from gait.reference import (
    DEFAULT_ANKLE_WIDTH_M,
    DEFAULT_MARKER_DIAMETER_M,
    ankle_points,
    annotated_phases,
    fill_short_gaps,
    trial_walking_frame,
)
from gait.smoothing import finite_runs, lowpass
from gait.steps import foot_placements
from kviz.errors import file_error
from kviz.vocabulary import N_JOINTS, GaitEvent, Joint, Side

PROJECT_ROOT = Path(__file__).resolve().parents[2]
# Plug-in Gait leg length (ASIS to medial malleolus) over body height: 0.523-0.540, mean 0.530,
# for the seven subjects in shared/data/mocap whose PROCESSING holds both.
LEG_LENGTH_OF_HEIGHT = 0.530
# Without a measured leg length: this percentile of the ASIS-ankle joint centre distance, the
# leg (nearly) straight at heel strike (assumed; -6 to +10 % off the stated leg length on the six
# overground files that state one).
LEG_LENGTH_PERCENTILE = 95.0
# The hip joint centre: Davis, Ounpuu, Tyburski & Gage 1991 (Hum Mov Sci 10:575), as Vicon
# Plug-in Gait computes it: C = 0.115 L - 15.3 mm, theta 28.4 deg, beta 18 deg, and the ASIS-
# trochanter distance 0.1288 L - 48.56 mm where it was not measured.
DAVIS_THETA_RAD, DAVIS_BETA_RAD = np.radians(28.4), np.radians(18.0)
ELBOW_WIDTH_OF_HEIGHT = 0.045  # (assumed; 66-80 mm at 1.51-1.79 m in the PiG full-body files)
# Plug-in Gait's shoulder joint centres (LHUP, RHUP) sit 56-58 mm below the SHO marker in the
# three full-body files.
SHOULDER_BELOW_MARKER_M = 0.057
# The neck joint between SpineShoulder and the head, as body.py places it (Winter Fig. 4.1).
NECK_ALONG_HEAD = (0.5 * CHIN_HEIGHT - 0.5 * SHOULDER_HEIGHT) / (
    0.5 * (CHIN_HEIGHT + 1.0) - SHOULDER_HEIGHT)
# The thigh wand's plane is used for the knee axis if it lies within this of the pelvis's
# mediolateral axis (median over the trial): 1-18 degrees on the Plug-in Gait files, 47 on
# walk.c3d (CGM2.1 markers).
MAX_WAND_AXIS_DEG = 30.0
MIN_WALK_S = 1.0
MIN_HEIGHT_M, MAX_HEIGHT_M = 1.0, 2.3  # capture/sim/anthropometry.py scales within these
SIDES = ((Side.LEFT, 1.0), (Side.RIGHT, -1.0))
LEG_MARKERS = tuple(f"{s}{m}" for m in ("KNE", "HEE", "TOE") for s in "LR")
UPPER_MARKERS = ("C7", "CLAV", "LSHO", "RSHO", "LELB", "RELB", "LWRA", "LWRB", "RWRA", "RWRB")
OPTIONAL_MARKERS = ("LPSI", "RPSI", "SACR", "LTHI", "RTHI", "T10", "STRN", "LFIN", "RFIN",
                    "LFHD", "RFHD", "LBHD", "RBHD")
_STRIKE_AND_OFF = (GaitEvent.FOOT_STRIKE, GaitEvent.FOOT_OFF)


@dataclass(frozen=True)
class MocapWalkingBody(WalkingBody):
    """A WalkingBody replayed from a mocap file."""

    source: str = ""  # the file
    file_time_offset_s: float = 0.0  # the file's (absolute) time = times_s + this
    world_from_lab: np.ndarray = field(default_factory=lambda: np.eye(4))  # (4, 4)
    height_m: float = np.nan  # as used for the anthropometry
    notes: tuple[str, ...] = ()  # what came from which markers, what was synthesised or assumed


def mocap_walk_body(subject: SubjectSpec, recordings: RecordingsSpec, rng: np.random.Generator,
                    rate_hz: float = 240.0) -> MocapWalkingBody:
    """subject.motion replayed (see the module docstring); rng is not used."""
    path = motion_path(subject.motion)
    return body_from_trial(read_mocap(path), subject.id, recordings, rate_hz,
                           read_processing(path))


def motion_path(motion: str) -> Path:
    path = Path(motion).expanduser()
    shared = Path(os.environ.get("KVIZ_SHARED_DATA", PROJECT_ROOT.parent / "shared" / "data"))
    candidates = [path] if path.is_absolute() else [Path.cwd() / path, shared / "mocap" / path]
    found = next((p for p in candidates if p.is_file()), None)
    if found is None:
        raise file_error(motion, "no such mocap file (looked for "
                                 f"{' and '.join(str(p) for p in candidates)})")
    return found


def read_processing(path: Path) -> dict[str, float]:
    """A C3D's PROCESSING numbers (Vicon: mm, kg) that are > 0; {} for a TRC."""
    if path.suffix.lower() != ".c3d":
        return {}
    import ezc3d  # as gait.mocap: only where a C3D is read

    group = ezc3d.c3d(str(path))["parameters"].get("PROCESSING", {})
    values = {name: p.get("value", []) for name, p in group.items() if isinstance(p, dict)}
    return {name.replace(" ", ""): float(v[0]) for name, v in values.items()
            if len(v) and np.asarray(v).dtype.kind in "iuf" and float(v[0]) > 0}


def body_from_trial(trial: MocapTrial, subject_id: str, recordings: RecordingsSpec,
                    rate_hz: float = 240.0, processing: dict[str, float] | None = None
                    ) -> MocapWalkingBody:
    """The walk in a trial; processing: its PROCESSING numbers (read_processing)."""
    walk = _walk(trial, recordings, rate_hz, processing or {})
    measured_m, m, world_from_lab = walk.measured_m, walk.markers_m, walk.world_from_lab
    joints, pelvis_rotation = _lower_joints(m, measured_m)
    # SpineBase starts at x = start_x_m and stays about y = 0.
    world_from_lab[:3, 3] = [recordings.start_x_m - joints[0, Joint.SPINE_BASE, 0],
                             -joints[:, Joint.SPINE_BASE, 1].mean(), 0.0]
    joints += world_from_lab[:3, 3]
    m = {label: series + world_from_lab[:3, 3] for label, series in m.items()}
    body = anthropometry(measured_m["Height"])
    upper = _upper_joints(joints, m, body, measured_m, pelvis_rotation)
    times_s, t0_s = walk.times_s, walk.t0_s
    return MocapWalkingBody(
        subject=subject_id, times_s=times_s, joints_m=joints,
        capsules=_capsules(joints, m, body.radii_m, 0.5 * measured_m["MarkerDiameter"]),
        markers_m={label: m[label] for label in (*PIG_LABELS, "SACR") if label in m},
        placements=_placements(trial, times_s, joints, t0_s),
        ankle_width_m=0.5 * (measured_m["LAnkleWidth"] + measured_m["RAnkleWidth"]),
        marker_diameter_m=measured_m["MarkerDiameter"],
        gait_events=tuple(TrueGaitEvent(e.time_s - t0_s, GaitEvent(e.label), e.side)
                          for e in trial.events if e.side and e.label in _STRIKE_AND_OFF
                          and 0.0 <= e.time_s - t0_s <= times_s[-1]),
        pig_measurements_mm={name: 1000.0 * value for name, value in measured_m.items()} | {
            "Bodymass": (processing or {}).get("Bodymass", body.mass_kg)},
        source=trial.source, file_time_offset_s=t0_s, world_from_lab=world_from_lab,
        height_m=measured_m["Height"], notes=(*walk.notes, upper))


@dataclass(frozen=True)
class _Walk:
    world_from_lab: np.ndarray  # (4, 4), the rotation only so far
    t0_s: float  # the walk's first sample on the file's clock
    times_s: np.ndarray  # (n,) from 0 at rate_hz
    markers_m: dict[str, np.ndarray]  # (n, 3) each, rotated into the world
    measured_m: dict[str, float]  # Plug-in Gait subject measurements
    notes: tuple[str, ...]


def _walk(trial: MocapTrial, recordings: RecordingsSpec, rate_hz: float,
          processing: dict[str, float]) -> _Walk:
    _check_markers(trial)
    frame, treadmill = trial_walking_frame(trial)
    if treadmill:
        raise file_error(trial.source, "a treadmill trial: the simulator replays overground "
                                       "walks only")
    world_from_lab = np.eye(4)
    world_from_lab[:3, :3] = np.stack([frame.progression, frame.lateral, frame.up])
    markers = _prepared_markers(trial, world_from_lab[:3, :3])
    span = _walk_span(trial, markers, recordings)
    markers = {label: m[span] for label, m in markers.items() if np.isfinite(m[span]).all()}
    measured_m, notes = _measurements_m(trial, processing, markers)
    t0_s = float(trial.times_s[span][0])
    times_s, resampled = _resampled(trial.times_s[span] - t0_s, markers, rate_hz)
    return _Walk(world_from_lab, t0_s, times_s, resampled, measured_m, notes)


# --- Markers ---------------------------------------------------------------------------------


def _check_markers(trial: MocapTrial) -> None:
    missing = [label for label in ("LASI", "RASI", *LEG_MARKERS) if not trial.has(label)]
    labels = MarkerLabels()
    missing += ["/".join(labels.ankle(side)) for side in Side
                if trial.first_present(labels.ankle(side)) is None]
    if not (trial.has("SACR") or (trial.has("LPSI") and trial.has("RPSI"))):
        missing.append("SACR or LPSI+RPSI")
    if missing:
        raise file_error(trial.source, f"not usable as simulator motion: no data for "
                                       f"{', '.join(missing)} (Plug-in Gait lower-body markers)")


def _prepared_markers(trial: MocapTrial, world_from_lab: np.ndarray) -> dict[str, np.ndarray]:
    """(n, 3) rotated into the world, gaps bridged, low-passed; the ankle joint centres as
    gait.reference makes them, under "ankle L" / "ankle R"."""
    labels = [x for x in ("LASI", "RASI", *LEG_MARKERS, *PIG_LABELS, *UPPER_MARKERS,
                          *OPTIONAL_MARKERS) if trial.has(x)]
    markers = {x: lowpass(fill_short_gaps(trial.marker(x), trial.rate_hz), trial.rate_hz)
               for x in dict.fromkeys(labels)}
    ankles = ankle_points(trial)
    markers |= {f"ankle {side.value}": ankles.of(side) for side in Side}
    return {label: m @ world_from_lab.T for label, m in markers.items()}


def _walk_span(trial: MocapTrial, markers: dict[str, np.ndarray], recordings: RecordingsSpec
               ) -> slice:
    """The longest run of frames with every marker needed, cut where the pelvis markers'
    centre has covered walk_length_m."""
    back = ("SACR",) if "LPSI" not in markers or "RPSI" not in markers else ("LPSI", "RPSI")
    needed = ("LASI", "RASI", *back, *LEG_MARKERS, "ankle L", "ankle R")
    finite = np.all([np.isfinite(markers[x]).all(axis=1) for x in needed], axis=0)
    start, stop = max(finite_runs(finite), key=lambda run: run[1] - run[0], default=(0, 0))
    if stop - start < MIN_WALK_S * trial.rate_hz:
        raise file_error(trial.source, f"not usable as simulator motion: fewer than {MIN_WALK_S}"
                                       " s of frames hold all the lower-body markers")
    pelvis = np.mean([markers[x][start:stop] for x in ("LASI", "RASI", *back)], axis=0)
    covered = pelvis[:, 0] - pelvis[0, 0] >= recordings.walk_length_m
    return slice(start, start + int(np.argmax(covered)) + 1 if covered.any() else stop)


def _resampled(times_s: np.ndarray, markers: dict[str, np.ndarray], rate_hz: float
               ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    grid_s = np.arange(0.0, times_s[-1] + 1e-9, 1.0 / rate_hz)
    stacked = CubicSpline(times_s, np.stack(list(markers.values()), axis=1), axis=0)(grid_s)
    return grid_s, {label: stacked[:, k] for k, label in enumerate(markers)}


# --- Subject measurements --------------------------------------------------------------------


def _measurements_m(trial: MocapTrial, processing: dict[str, float], m: dict[str, np.ndarray]
                    ) -> tuple[dict[str, float], tuple[str, ...]]:
    """Plug-in Gait subject measurements in metres under their PROCESSING names: the file's
    where it has them, else estimated or assumed (each noted)."""
    out, notes = {}, []

    def take(name: str, fallback_m: float, how: str) -> float:
        out[name] = processing[name] / 1000.0 if name in processing else fallback_m
        if name not in processing:
            notes.append(f"{name} {1000 * fallback_m:.0f} mm {how}")
        return out[name]

    for letter in "LR":
        take(f"{letter}LegLength", float(np.percentile(np.linalg.norm(
            m[f"{letter}ASI"] - m[f"ankle {letter}"], axis=1), LEG_LENGTH_PERCENTILE)),
            "estimated (ASIS to ankle joint centre)")
    height_m = take("Height", 0.5 * (out["LLegLength"] + out["RLegLength"]) / (
        LEG_LENGTH_OF_HEIGHT), "from the leg length")
    if not MIN_HEIGHT_M <= height_m <= MAX_HEIGHT_M:
        raise file_error(trial.source, f"body height {height_m:.2f} m is outside "
                                       f"{MIN_HEIGHT_M}-{MAX_HEIGHT_M} m")
    take("InterAsisDistance", float(np.median(np.linalg.norm(m["LASI"] - m["RASI"], axis=1))),
         "from the markers")
    for side in Side:
        letter = side.value
        take(f"{letter}AsisTrocanterDistance", 0.1288 * out[f"{letter}LegLength"] - 0.04856,
             "(Davis et al. 1991)")
        take(f"{letter}KneeWidth", KNEE_WIDTH * height_m, "(assumed)")
        if f"{letter}ELB" in m:
            take(f"{letter}ElbowWidth", ELBOW_WIDTH_OF_HEIGHT * height_m, "(assumed)")
        # The ankle widths and marker diameter as gait.reference takes them.
        width_m = trial.ankle_width_m(side)
        out[f"{letter}AnkleWidth"] = width_m if np.isfinite(width_m) else DEFAULT_ANKLE_WIDTH_M
    diameter_m = trial.marker_diameter_m
    out["MarkerDiameter"] = diameter_m if np.isfinite(diameter_m) else DEFAULT_MARKER_DIAMETER_M
    return out, tuple(notes)


# --- Joints ----------------------------------------------------------------------------------


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _without(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The unit part of v (n, 3) perpendicular to the unit axis (n, 3)."""
    return _unit(v - np.sum(v * axis, axis=1, keepdims=True) * axis)


def _chord_centre(marker_m: np.ndarray, proximal_m: np.ndarray, medial: np.ndarray,
                  offset_m: float, wand_m: np.ndarray | None = None) -> np.ndarray:
    """Plug-in Gait's chord function: the joint centre offset_m from a lateral marker M, at a
    right angle to the proximal joint centre P, in the plane of P, M and the wand marker W;
    without W, or where its plane puts the joint axis more than MAX_WAND_AXIS_DEG off the
    medial axis given (walk.c3d's CGM2.1 thigh markers), in the plane of P, M and that axis."""
    segment = _unit(proximal_m - marker_m)
    towards = _without(medial, segment)
    if wand_m is not None:
        wand = _without(wand_m - marker_m, segment)
        wand *= np.sign(np.sum(wand * towards, axis=1, keepdims=True))  # medial, not lateral
        if np.median(np.sum(wand * towards, axis=1)) > np.cos(np.radians(MAX_WAND_AXIS_DEG)):
            towards = wand
    ratio = offset_m / np.linalg.norm(proximal_m - marker_m, axis=1, keepdims=True)
    return marker_m + offset_m * (ratio * segment + np.sqrt(1 - ratio**2) * towards)


def _hip_centre(origin_m: np.ndarray, rotation: np.ndarray, measured_m: dict[str, float],
                side: Side) -> np.ndarray:
    """Davis et al. 1991 in the pelvis frame (x forward, y left, z up; origin mid-ASIS)."""
    letter, sign = side.value, 1.0 if side is Side.LEFT else -1.0
    c_m = 0.115 * 0.5 * (measured_m["LLegLength"] + measured_m["RLegLength"]) - 0.0153
    reach_m = measured_m[f"{letter}AsisTrocanterDistance"] + 0.5 * measured_m["MarkerDiameter"]
    theta, beta = DAVIS_THETA_RAD, DAVIS_BETA_RAD
    local = [c_m * np.cos(theta) * np.sin(beta) - reach_m * np.cos(beta),
             sign * (0.5 * measured_m["InterAsisDistance"] - c_m * np.sin(theta)),
             -c_m * np.cos(theta) * np.cos(beta) - reach_m * np.sin(beta)]
    return origin_m + rotation @ np.array(local)


def _lower_joints(m: dict[str, np.ndarray], measured_m: dict[str, float]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(n, 25, 3) with the legs and SpineBase filled, and the pelvis rotation (n, 3, 3): x
    forward, y to the left (RASI to LASI), z up; origin mid-ASIS (Plug-in Gait's pelvis)."""
    origin = 0.5 * (m["LASI"] + m["RASI"])
    back = 0.5 * (m["LPSI"] + m["RPSI"]) if "LPSI" in m and "RPSI" in m else m["SACR"]
    left = _unit(m["LASI"] - m["RASI"])
    forward = _without(origin - back, left)
    rotation = np.stack([forward, left, np.cross(forward, left)], axis=2)
    joints = np.full((len(origin), N_JOINTS, 3), np.nan)
    for side, sign in SIDES:
        j, letter = _side_joints(side), side.value
        joints[:, j["hip"]] = _hip_centre(origin, rotation, measured_m, side)
        joints[:, j["knee"]] = _chord_centre(
            m[f"{letter}KNE"], joints[:, j["hip"]], -sign * left,
            0.5 * (measured_m[f"{letter}KneeWidth"] + measured_m["MarkerDiameter"]),
            m.get(f"{letter}THI"))
        joints[:, j["ankle"]] = m[f"ankle {letter}"]
        joints[:, j["foot"]] = joints[:, j["ankle"]] + FOOT_JOINT_ALONG_BALL * (
            m[f"{letter}TOE"] - joints[:, j["ankle"]])
    hips = 0.5 * (joints[:, Joint.HIP_LEFT] + joints[:, Joint.HIP_RIGHT])
    joints[:, Joint.SPINE_BASE] = hips + SPINE_BASE_ABOVE_HIPS_OF_HEIGHT * (
        measured_m["Height"] * rotation[:, :, 2])
    return joints, rotation


def _upper_joints(joints: np.ndarray, m: dict[str, np.ndarray], body: Anthropometry,
                  measured_m: dict[str, float], pelvis_rotation: np.ndarray) -> str:
    """Trunk, head and arms from the markers where the file has them all, else synthesised;
    -> a note saying which."""
    heads = tuple(x for x in ("LFHD", "RFHD", "LBHD", "RBHD") if x in m)
    missing = [x for x in UPPER_MARKERS if x not in m] + ([] if heads else ["head markers"])
    if missing:
        _upper_synthesised(joints, body, pelvis_rotation)
        return f"upper body: synthesised (no {' '.join(missing)})"
    _upper_from_markers(joints, m, body, measured_m, heads)
    return f"upper body: from {' '.join((*UPPER_MARKERS, *heads))}"


def _upper_from_markers(joints: np.ndarray, m: dict[str, np.ndarray], body: Anthropometry,
                        measured_m: dict[str, float], heads: tuple[str, ...]) -> None:
    shoulders = 0.5 * (m["C7"] + m["CLAV"])
    mid = 0.5 * (m["T10"] + m["STRN"]) if "T10" in m and "STRN" in m else 0.5 * (
        joints[:, Joint.SPINE_BASE] + shoulders)
    head = np.mean([m[x] for x in heads], axis=0)
    up = _unit(shoulders - mid)
    left = np.cross(up, _without(m["CLAV"] - m["C7"], up))
    joints[:, Joint.SPINE_SHOULDER], joints[:, Joint.SPINE_MID] = shoulders, mid
    joints[:, Joint.HEAD] = head
    joints[:, Joint.NECK] = shoulders + NECK_ALONG_HEAD * (head - shoulders)
    for side, sign in SIDES:
        j, letter = _side_joints(side), side.value
        shoulder = m[f"{letter}SHO"] - SHOULDER_BELOW_MARKER_M * up
        elbow = _chord_centre(m[f"{letter}ELB"], shoulder, -sign * left, 0.5 * (
            measured_m[f"{letter}ElbowWidth"] + measured_m["MarkerDiameter"]))
        wrist = 0.5 * (m[f"{letter}WRA"] + m[f"{letter}WRB"])
        along = _unit(m[f"{letter}FIN"] - wrist if f"{letter}FIN" in m else wrist - elbow)
        thumb_side = _without(m[f"{letter}WRA"] - m[f"{letter}WRB"], along)
        angle = np.radians(THUMB_ANGLE_DEG)
        for name, point in (("shoulder", shoulder), ("elbow", elbow), ("wrist", wrist),
                            ("hand", wrist + HAND_JOINT_ALONG_HAND * body.hand_m * along),
                            ("hand_tip", wrist + body.hand_m * along),
                            ("thumb", wrist + 0.5 * body.hand_m * (
                                np.cos(angle) * along + np.sin(angle) * thumb_side))):
            joints[:, j[name]] = point


def _upper_synthesised(joints: np.ndarray, body: Anthropometry, pelvis_rotation: np.ndarray
                       ) -> None:
    """body.py's upright trunk and head on the real pelvis; each arm swings with the other
    leg, by how far that ankle is ahead of the pelvis (+1 furthest ahead, -1 furthest back)."""
    thorax = thorax_rotation(pelvis_rotation)
    _trunk_joints(joints, body, joints[:, Joint.SPINE_BASE], thorax)
    for side, other in ((Side.LEFT, Joint.ANKLE_RIGHT), (Side.RIGHT, Joint.ANKLE_LEFT)):
        ahead = joints[:, other, 0] - joints[:, Joint.SPINE_BASE, 0]
        centred = ahead - 0.5 * (ahead.max() + ahead.min())
        _arm_joints(joints, side, body, thorax, centred / max(0.5 * np.ptp(ahead), 1e-6))


def _capsules(joints: np.ndarray, m: dict[str, np.ndarray], radii_m: dict[str, float],
              marker_radius_m: float) -> Capsules:
    """As body.py's; the foot from the heel's centre of curvature to the ball, placed from the
    HEE and TOE markers so that the capsule touches the floor where the marker is lowest."""
    rows = [("trunk", "trunk", "C", joints[:, Joint.SPINE_BASE], joints[:, Joint.SPINE_SHOULDER]),
            ("head", "head", "C", joints[:, Joint.NECK], joints[:, Joint.HEAD])]
    for side in Side:
        j, word, r_m = _side_joints(side), side.name.lower(), radii_m["foot"]
        heel, toe = m[f"{side.value}HEE"], m[f"{side.value}TOE"]
        along = _unit(toe - heel)
        up = _without(np.broadcast_to([0.0, 0.0, 1.0], heel.shape), along)
        heel_end = heel + (marker_radius_m + r_m) * along + (r_m - heel[:, 2].min()) * up
        ball_end = toe + (r_m - toe[:, 2].min()) * up
        for segment, start, end in (
            ("thigh", joints[:, j["hip"]], joints[:, j["knee"]]),
            ("shank", joints[:, j["knee"]], joints[:, j["ankle"]]),
            ("foot", heel_end, ball_end),
            ("upper_arm", joints[:, j["shoulder"]], joints[:, j["elbow"]]),
            ("forearm", joints[:, j["elbow"]], joints[:, j["wrist"]]),
            ("hand", joints[:, j["wrist"]], joints[:, j["hand_tip"]]),
        ):
            rows.append((f"{segment}_{word}", segment, side.value, start, end))
    return Capsules(names=tuple(row[0] for row in rows), sides=tuple(row[2] for row in rows),
                    radii_m=np.array([radii_m[row[1]] for row in rows]),
                    start_m=np.stack([row[3] for row in rows], axis=1),
                    end_m=np.stack([row[4] for row in rows], axis=1))


# --- Placements ------------------------------------------------------------------------------


def _placements(trial: MocapTrial, times_s: np.ndarray, joints: np.ndarray, t0_s: float
                ) -> tuple[FootPlacementTruth, ...]:
    """One per crossing of the ankle joint centres along +X as gait/events.py finds them,
    timed at the exact sign change; the planted ankle joint centre is its median over the
    file's annotated stance (Foot Strike to Foot Off) that holds the crossing, else over
    gait/steps.py's stance window (halfway to the neighbouring crossings)."""
    left, right = joints[:, Joint.ANKLE_LEFT], joints[:, Joint.ANKLE_RIGHT]
    along = left[:, 0] - right[:, 0]
    changes = np.flatnonzero(along[:-1] * along[1:] < 0)
    crossings = ankle_crossings(times_s, left[:, 0], right[:, 0])
    windows = foot_placements(crossings, times_s, left, right)
    stances = annotated_phases(trial, GaitEvent.FOOT_STRIKE, GaitEvent.FOOT_OFF)
    placements = []
    for crossing, window in zip(crossings, windows, strict=True):
        i = changes[np.argmin(np.abs(times_s[changes] - crossing.time_s))]
        time_s = times_s[i] + (times_s[i + 1] - times_s[i]) * along[i] / (along[i] - along[i + 1])
        stance = next((s for s in stances if s.side is crossing.stance
                       and s.holds(time_s + t0_s)), None)
        position = window.position_m
        if stance is not None:
            inside = (times_s + t0_s >= stance.start_s) & (times_s + t0_s <= stance.stop_s)
            position = np.median((left if crossing.stance is Side.LEFT else right)[inside], axis=0)
        placements.append(FootPlacementTruth(crossing.stance.value, float(time_s), position))
    return tuple(placements)
