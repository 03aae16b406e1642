"""`kviz import gist`: GIST walk folders into the store, one recording per walk.

Every file is parsed before anything is written, and a recording is built in a staging folder
and moved into place whole (kviz.store.staged_recording): a malformed row leaves no half
recording behind and an existing recording is never touched.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from blueprints.capture import capture_blueprint
from blueprints.files import CAPTURE_BLUEPRINT, save_blueprint
from capture.gist import GistWalk, is_walk_folder, read_walk
from kviz.errors import file_error
from kviz.manifest import (
    Frame,
    Manifest,
    RecordingState,
    TrackingStates,
    sensor_entry_for,
    write_manifest,
)
from kviz.sensor_writer import SensorRrdWriter
from kviz.store import new_recording_id, staged_recording, utc_now_iso
from kviz.vocabulary import N_JOINTS, TrackingState

GIST_CLOCK = (
    "GIST file time: seconds of the capture computer's minute, unwrapped (60-s period) onto one "
    "clock per walk; no date, so capture_time counts from the Unix epoch"
)
GIST_NOTES = (
    "Imported from the GIST six-Kinect-v2 dataset (Jun et al. 2020, IEEE Access 8:139881).",
    "Coordinates are the dataset's floor frame (Z up, walking along +Y); world_from_sensor is "
    "identity. Each concurrent sensor pair (K1,K2), (K3,K4), (K5,K6) has its own origin along Y.",
    "The source has no tracking states: joints are stored as Tracked, except rows of "
    "uninitialised values (listed below, if any), stored as NotTracked with NaN positions.",
)


def import_walk(folder: Path, recording_dir: Path) -> Manifest:
    """One GIST walk folder -> one recording: `<sensor>.rrd` per file and a manifest."""
    walk = read_walk(folder)
    recording_dir = Path(recording_dir)
    recording_id = new_recording_id()
    with staged_recording(recording_dir) as staging:
        entries = {}
        for gist_file, times_s in zip(walk.files, walk.times_s, strict=True):
            path = staging / f"{gist_file.sensor_id}.rrd"
            n_frames = times_s.shape[0]
            states = np.full((n_frames, N_JOINTS), TrackingState.TRACKED, dtype=np.uint8)
            states[gist_file.garbage_rows] = TrackingState.NOT_TRACKED
            with SensorRrdWriter(
                path, gist_file.sensor_id, recording_id, recording_name=recording_dir.name
            ) as writer:
                writer.write_skeletons(times_s, gist_file.positions_m, states)
            entries[gist_file.sensor_id] = sensor_entry_for(
                path,
                staging,
                frames=n_frames,
                t_first_s=float(times_s[0]),
                t_last_s=float(times_s[-1]),
                tracking_states=TrackingStates.ABSENT_STORED_AS_TRACKED,
                source=str(gist_file.path.resolve()),
            )
        manifest = _manifest(walk, recording_dir.name, recording_id, entries)
        write_manifest(staging, manifest)
        save_blueprint(capture_blueprint(list(entries)), staging, CAPTURE_BLUEPRINT)
    return manifest


def _manifest(walk: GistWalk, name: str, recording_id: str, entries: dict) -> Manifest:
    return Manifest(
        recording=name,
        recording_id=recording_id,
        state=RecordingState.COMPLETE,
        sensors=entries,
        created_utc=utc_now_iso(),
        clock=GIST_CLOCK,
        frame=Frame.WORLD,
        subject=walk.name.split("_", 1)[0],
        source=str(walk.folder.resolve()),
        notes=GIST_NOTES + _garbage_notes(walk),
    )


def _garbage_notes(walk: GistWalk) -> tuple[str, ...]:
    notes = []
    for gist_file in walk.files:
        rows = np.flatnonzero(gist_file.garbage_rows) + 1
        if rows.size:
            notes.append(
                f"{gist_file.sensor_id}: source row(s) {', '.join(map(str, rows))} of "
                f"{gist_file.path.name} hold uninitialised values; stored as NotTracked (NaN)."
            )
    return tuple(notes)


def walk_folders(folder: Path) -> list[Path]:
    """The walk folders to import: the folder itself if it is one, else its walk subfolders
    (searched recursively)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise file_error(folder, "no such folder")
    if is_walk_folder(folder):
        return [folder]
    walks = sorted({p.parent for p in folder.rglob("*_SkeletonData*.csv")})
    if not walks:
        raise file_error(folder, "no GIST walk folders (*_SkeletonData<n>.csv files) inside")
    return walks


def import_gist(
    folder: Path, out_dir: Path, on_walk: Callable[[Path], None] | None = None
) -> list[tuple[Path, Manifest]]:
    """A walk folder into `out_dir` as a recording; a folder of walks into `out_dir/<walk>`."""
    folder, out_dir = Path(folder), Path(out_dir)
    walks = walk_folders(folder)
    if walks == [folder]:
        targets = [(folder, out_dir)]
    else:
        targets = [(walk, out_dir / walk.name) for walk in walks]
        for _, target in targets:  # refuse before importing anything
            if target.exists() and any(target.iterdir()):
                raise file_error(target, "exists and is not empty; nothing was overwritten")
    imported = []
    for walk, target in targets:
        imported.append((target, import_walk(walk, target)))
        if on_walk is not None:
            on_walk(walk)
    return imported
