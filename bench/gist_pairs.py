"""Every normal GIST walk, sensor by sensor and concurrent pair by pair: steps, crossings, the
residual clock offset of each pair and how much correcting it brings the two sensors'
crossing times together.

    .venv/bin/python bench/gist_pairs.py [GIST_FOLDER]

Each walk is imported into a temporary store (kviz.gist_import) and read back from its .rrd
files (kviz.sensor_reader), the real data path. The analysis of one sensor or one fused pair is
the paper's: resample onto the 30 Hz grid, average the sensors present (gait.fusion.fuse_mean),
low-pass, walking frame from SpineBase, crossings and steps of the ankles (all steps kept: the
acceleration-phase exclusions are about where a walk starts, and these files are pieces of it).

tests/test_gist_gait.py imports this module, so the table and its assertions describe one
analysis.
"""

from __future__ import annotations

import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gait.events import Crossing
from gait.extract import GaitExtractor
from gait.fusion import fuse_mean
from gait.resample import GRID_RATE_HZ, resample, time_grid
from gait.smoothing import finite_runs, lowpass
from gait.steps import Step
from gait.time_offsets import PairOffset, SensorOffsets, corrected_times, estimate_pair_offset
from gait.walking_frame import WalkingFrame, walking_frame
from kviz.gist_import import import_walk
from kviz.manifest import read_manifest
from kviz.sensor_reader import read_skeletons
from kviz.vocabulary import N_JOINTS, Joint, TrackingState

PAIRS = (("K1", "K2"), ("K3", "K4"), ("K5", "K6"))  # concurrent, seeing the same steps
# A crossing is observable by a sensor that saw both ankles throughout this long before and
# after it: the detector needs the ankle difference on the old side of its band before the
# crossing and on the new side after it, and at 0.2 s from a crossing it is 0.2-0.3 m.
OBSERVABLE_MARGIN_S = 0.2
# Two sensors' crossings are the same one within a quarter of a step (steps take 0.6 s): far
# wider than crossing jitter (tens of ms), far narrower than the next crossing.
MATCH_TOLERANCE_S = 0.15
# The only joints the analysis uses (walking frame, crossings, placements); the others are left
# out of resampling and filtering, where they would only cost time.
JOINTS_USED = (Joint.SPINE_BASE, Joint.ANKLE_LEFT, Joint.ANKLE_RIGHT)


@dataclass(frozen=True)
class Track:
    """One sensor's skeletons: times_s (n,), positions_m (n, 25, 3), NaN where not tracked
    and for the joints outside JOINTS_USED."""

    sensor_id: str
    times_s: np.ndarray
    positions_m: np.ndarray


@dataclass(frozen=True)
class Analysis:
    grid_s: np.ndarray  # (F,) the 30 Hz grid
    ankle_difference_m: np.ndarray  # (F,) left minus right ankle along progression, NaN gaps
    frame: WalkingFrame
    crossings: list[Crossing]
    steps: list[Step]

    def observable(self, times_s: np.ndarray, margin_s: float = OBSERVABLE_MARGIN_S
                   ) -> np.ndarray:
        """(k,) times -> (k,) bool: both ankles present throughout [t - margin, t + margin]."""
        times_s = np.asarray(times_s, dtype=np.float64)
        inside = np.zeros(times_s.shape, dtype=bool)
        for start, stop in finite_runs(np.isfinite(self.ankle_difference_m)):
            first, last = self.grid_s[start], self.grid_s[stop - 1]
            inside |= (times_s - margin_s >= first) & (times_s + margin_s <= last)
        return inside

    @property
    def step_times_s(self) -> np.ndarray:
        return np.array([s.step_time_s for s in self.steps])


@dataclass(frozen=True)
class PairComparison:
    sensors: tuple[str, str]
    offset: PairOffset  # b's clock minus a's
    a: Analysis
    b: Analysis
    fused: Analysis  # both sensors averaged, on their own clocks (the paper's way)
    fused_corrected: Analysis  # the same after subtracting the offset from b's times
    matches: list[tuple[Crossing, Crossing]]  # a's and b's crossing, same foot, same instant
    unmatched_a: list[Crossing]  # observable by b (after correction) but not found by b
    unmatched_b: list[Crossing]

    def disagreement_ms(self, corrected: bool) -> float:
        """Mean |t_b - t_a| over the matched crossings (t_b corrected by the offset or not)."""
        if not self.matches:
            return float("nan")
        shift = self.offset.offset_s if corrected else 0.0
        return 1000.0 * float(np.mean([abs(cb.time_s - shift - ca.time_s)
                                       for ca, cb in self.matches]))


@dataclass(frozen=True)
class WalkResult:
    name: str
    tracks: dict[str, Track]
    sensors: dict[str, Analysis]
    pairs: list[PairComparison]
    offsets: SensorOffsets  # every overlapping pair of the walk, combined per sensor


def read_tracks(recording_dir: Path) -> dict[str, Track]:
    manifest = read_manifest(recording_dir)
    tracks = {}
    for sensor_id in manifest.sensor_ids():
        stream = read_skeletons(recording_dir / manifest.sensors[sensor_id].file, sensor_id)
        tracked = stream.states == TrackingState.TRACKED
        tracked[:, [j for j in range(N_JOINTS) if j not in JOINTS_USED]] = False
        positions = np.where(tracked[..., None], stream.positions_m, np.nan)
        tracks[sensor_id] = Track(sensor_id, stream.times_s, positions)
    return tracks


def analyse(tracks: Sequence[Track], offsets_s: Sequence[float] | None = None) -> Analysis:
    """Resample the tracks (times corrected by offsets_s, if given) onto one grid, average,
    low-pass, and extract crossings and steps."""
    offsets_s = [0.0] * len(tracks) if offsets_s is None else offsets_s
    times = [corrected_times(t.times_s, o) for t, o in zip(tracks, offsets_s, strict=True)]
    grid = time_grid(min(t[0] for t in times), max(t[-1] for t in times))
    per_sensor = np.stack([
        resample(t, track.positions_m, np.isfinite(track.positions_m).all(axis=-1), grid)
        for t, track in zip(times, tracks, strict=True)
    ])
    fused = lowpass(fuse_mean(per_sensor), GRID_RATE_HZ)
    frame = walking_frame(fused[:, Joint.SPINE_BASE])
    left, right = fused[:, Joint.ANKLE_LEFT], fused[:, Joint.ANKLE_RIGHT]
    extractor = GaitExtractor(exclude_first_left_step=False, exclude_first_right_stride=False)
    extractor.extract(grid, left, right, frame)
    return Analysis(grid, frame.along(left - right), frame, extractor.crossings_,
                    extractor.steps_)


def match_crossings(a: Analysis, b: Analysis, offset_s: float
                    ) -> tuple[list[tuple[Crossing, Crossing]], list[Crossing], list[Crossing]]:
    """Pair a's crossings with b's (b's times corrected by offset_s): same swing foot, within
    MATCH_TOLERANCE_S, nearest first. Unmatched crossings are returned only where the other
    sensor could have seen them (Analysis.observable on its own clock)."""
    shift = offset_s if np.isfinite(offset_s) else 0.0
    matches, used = [], set()
    for ca in a.crossings:
        candidates = [(abs(cb.time_s - shift - ca.time_s), k) for k, cb in enumerate(b.crossings)
                      if cb.swing is ca.swing and k not in used]
        distance, k = min(candidates, default=(np.inf, -1))
        if distance <= MATCH_TOLERANCE_S:
            used.add(k)
            matches.append((ca, b.crossings[k]))
    matched_a = {id(ca) for ca, _ in matches}
    lone_a = [c for c in a.crossings if id(c) not in matched_a]
    lone_b = [c for k, c in enumerate(b.crossings) if k not in used]
    seen_by_b = b.observable(np.array([c.time_s + shift for c in lone_a]))
    seen_by_a = a.observable(np.array([c.time_s - shift for c in lone_b]))
    return (matches, [c for c, s in zip(lone_a, seen_by_b, strict=True) if s],
            [c for c, s in zip(lone_b, seen_by_a, strict=True) if s])


def compare_pair(track_a: Track, track_b: Track, a: Analysis, b: Analysis) -> PairComparison:
    fused = analyse([track_a, track_b])
    offset = estimate_pair_offset(track_a.times_s, track_a.positions_m, track_b.times_s,
                                  track_b.positions_m, fused.frame,
                                  sensor_ids=(track_a.sensor_id, track_b.sensor_id))
    shift = offset.offset_s if offset.estimated else 0.0
    fused_corrected = analyse([track_a, track_b], [0.0, shift])
    matches, unmatched_a, unmatched_b = match_crossings(a, b, offset.offset_s)
    return PairComparison((track_a.sensor_id, track_b.sensor_id), offset, a, b, fused,
                          fused_corrected, matches, unmatched_a, unmatched_b)


def analyse_walk(folder: Path, store_dir: Path) -> WalkResult:
    """Import one GIST walk folder into store_dir/<walk> and analyse it from there."""
    recording_dir = Path(store_dir) / folder.name
    import_walk(folder, recording_dir)
    tracks = read_tracks(recording_dir)
    sensors = {sid: analyse([track]) for sid, track in tracks.items()}
    pairs = [compare_pair(tracks[a], tracks[b], sensors[a], sensors[b]) for a, b in PAIRS]
    ids = list(tracks)
    offsets = SensorOffsets().fit(ids, [tracks[s].times_s for s in ids],
                                  [tracks[s].positions_m for s in ids], pairs[0].fused.frame)
    return WalkResult(folder.name, tracks, sensors, pairs, offsets)


def normal_walks(gist_folder: Path) -> list[Path]:
    return sorted(p for p in Path(gist_folder).glob("human*_normal*") if p.is_dir())


def pair_rows(result: WalkResult) -> list[str]:
    rows = []
    for pair in result.pairs:
        a, b = pair.sensors
        step_times = pair.fused.step_times_s
        rows.append(
            f"{result.name:<15} {a}-{b}  {len(pair.a.steps):>3} {len(pair.b.steps):>3} "
            f"{len(pair.fused.steps):>5} {len(pair.fused_corrected.steps):>5}  "
            f"{1000 * pair.offset.offset_s:>+7.1f} {pair.offset.overlap_s:>5.2f} "
            f"{pair.offset.correlation:>5.2f}  {len(pair.matches):>3} "
            f"{len(pair.unmatched_a) + len(pair.unmatched_b):>3}  "
            f"{pair.disagreement_ms(False):>6.1f} {pair.disagreement_ms(True):>6.1f}  "
            f"{np.mean(step_times) if len(step_times) else np.nan:>6.3f}"
        )
    return rows


HEADER = (
    f"{'walk':<15} {'pair':<5}  {'n_a':>3} {'n_b':>3} {'fused':>5} {'fcorr':>5}  "
    f"{'off_ms':>7} {'ovl_s':>5} {'corr':>5}  {'mat':>3} {'mis':>3}  "
    f"{'raw_ms':>6} {'cor_ms':>6}  {'step_s':>6}"
)
LEGEND = (
    "n_a, n_b: steps of each sensor alone; fused / fcorr: steps of the pair averaged, before / "
    "after correcting b's clock; off_ms: b's clock minus a's (t_b = t_a + offset); ovl_s: "
    "overlap compared; corr: correlation of the ankle differences at that lag; mat: crossings "
    "found by both; mis: crossings one sensor found where the other saw both ankles but found "
    "none; raw_ms / cor_ms: mean |t_b - t_a| of matched crossings before / after correction; "
    "step_s: mean fused step time."
)


def sensor_offset_row(result: WalkResult) -> str:
    cells = [f"{sid} {1000 * o:+6.1f}" if np.isfinite(o) else f"{sid}    nan"
             for sid, o in zip(result.offsets.sensor_ids_, result.offsets.offsets_s_,
                               strict=True)]
    return (f"{result.name:<15} {'  '.join(cells)}  groups {result.offsets.groups_.tolist()}  "
            f"max |misfit| {1000 * np.nanmax(np.abs(result.offsets.misfit_s_)):.1f} ms")


def main(argv: list[str]) -> int:
    default = Path(__file__).resolve().parents[2] / "shared" / "data" / "kinect2-gist"
    gist_folder = Path(argv[0]) if argv else default / "Pathological_Gaits"
    walks = normal_walks(gist_folder)
    if not walks:
        print(f"no human*_normal* walks in {gist_folder}", file=sys.stderr)
        return 1
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="kviz-gist-") as store:
        results = [analyse_walk(walk, Path(store)) for walk in walks]
    print(HEADER)
    for result in results:
        print("\n".join(pair_rows(result)))
    print("\n" + LEGEND)
    print("\nPer-sensor offsets o_s (t_s = t + o_s), least squares over every overlapping "
          "pair of the walk, zero mean per group:")
    for result in results:
        print(sensor_offset_row(result))
    print(f"\n{len(results)} walks in {time.perf_counter() - started:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
