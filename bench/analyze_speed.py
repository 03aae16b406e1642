"""How long `kviz analyze` takes on a six-sensor recording (target: a 10-s walk in <= 2 s wall).

    .venv/bin/python bench/analyze_speed.py [--durations 10 20 40] [--sensors 6]

Builds a store recording of a synthetic walker seen by N sensors (the walker of
tests/synthetic_walk.py, every sensor seeing the whole walk), then times the `kviz analyze`
command as a user runs it (a new process: imports included) and the analysis alone in-process.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from gait.pipeline import AnalysisOptions, FusionMethod
from kviz.analysis import analyse_recording
from kviz.calibration_file import Calibration, SensorCalibration, write_calibration
from kviz.manifest import Manifest, RecordingState, sensor_entry_for, write_manifest
from kviz.recording import Recording
from kviz.sensor_writer import SensorRrdWriter
from tests.synthetic_walk import walk
from tests.test_pipeline import observe, pose

KVIZ = Path(sys.executable).parent / "kviz"


def build(session: Path, duration_s: float, n_sensors: int) -> Path:
    w = walk(n_steps=int(duration_s / 0.55) - 2)
    rng = np.random.default_rng(0)
    recording = session / "walk"
    recording.mkdir(parents=True)
    entries, poses = {}, {}
    for k in range(n_sensors):
        sensor_id = f"K{k + 1}"
        side = 1 if k % 2 == 0 else -1
        poses[sensor_id] = pose([1.0 + 2.5 * (k // 2), 2.0 * side, 1.0], -90 * side, k % 5)
        times, joints, states = observe(w, poses[sensor_id], (0, 1e9), rng)
        path = recording / f"{sensor_id}.rrd"
        with SensorRrdWriter(path, sensor_id, "bench") as writer:
            writer.write_skeletons(times, joints, states)
        entries[sensor_id] = sensor_entry_for(path, recording, frames=len(times))
    write_manifest(recording, Manifest("walk", "bench", RecordingState.COMPLETE, entries,
                                       "2026-12-12T00:00:00+00:00", "bench"))
    write_calibration(session / "calibration" / "calibration.toml", Calibration(
        "marker 1", {s: SensorCalibration(m) for s, m in poses.items()}))
    return recording


def time_command(recording: Path, fusion: str) -> float:
    start = time.perf_counter()
    subprocess.run([str(KVIZ), "analyze", str(recording), "--fusion", fusion, "--force"],
                   check=True, capture_output=True)
    return time.perf_counter() - start


def time_in_process(recording: Path, fusion: str) -> float:
    start = time.perf_counter()
    analyse_recording(Recording.open(recording), AnalysisOptions(fusion=FusionMethod(fusion)))
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--durations", type=float, nargs="+", default=[10, 20, 40])
    parser.add_argument("--sensors", type=int, nargs="+", default=[6])
    args = parser.parse_args()
    print("| sensors | walk s | fusion | kviz analyze wall s | x realtime | analysis only s |")
    print("|---|---|---|---|---|---|")
    for n_sensors in args.sensors:
        for duration_s in args.durations:
            with tempfile.TemporaryDirectory() as folder:
                recording = build(Path(folder) / "session", duration_s, n_sensors)
                for fusion in ("paper", "robust"):
                    wall = min(time_command(recording, fusion) for _ in range(2))
                    alone = min(time_in_process(recording, fusion) for _ in range(2))
                    print(f"| {n_sensors} | {duration_s:.0f} | {fusion} | {wall:.2f} | "
                          f"{duration_s / wall:.1f} | {alone:.2f} |")


if __name__ == "__main__":
    main()
