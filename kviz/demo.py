"""`kviz demo`, for now: a real six-Kinect GIST walk imported into the store, checked, summarised.

The simulated six-sensor avenue demo (calibrate, record, analyse, compare) replaces this once
the simulator, calibration and gait stages exist (issues 4-7). Until then the demo runs what
exists, on shipped real data.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from kviz.errors import file_error
from kviz.gist_import import import_gist
from kviz.inspect import recording_summary
from kviz.report import print_recording
from kviz.store import create_session, data_root, is_recording_dir

PROJECT_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA_ENV = "KVIZ_SHARED_DATA"
DEMO_WALK = Path("kinect2-gist/Pathological_Gaits/human1_normal1")


def shared_data() -> Path:
    """The real data folder: $KVIZ_SHARED_DATA, else ../shared/data beside the project."""
    return Path(os.environ.get(SHARED_DATA_ENV, PROJECT_ROOT.parent / "shared" / "data"))


def run_demo(root: Path | None = None, walk: Path | None = None) -> int:
    walk = walk or shared_data() / DEMO_WALK
    if not walk.is_dir():
        raise file_error(walk, f"demo walk not found (set {SHARED_DATA_ENV} or pass --walk)")
    session = create_session(data_root(root), "demo", walk.name.split("_", 1)[0], "gist")
    recording_dir = session.path / walk.name
    if is_recording_dir(recording_dir):
        print(f"{recording_dir} exists already: checking it, not importing again")
    else:
        import_gist(walk, recording_dir)
        print(f"imported {walk} -> {recording_dir}")
    print_recording(recording_summary(recording_dir))
    print("\nopen it in the Rerun viewer (six skeletons with bones, on one timeline):")
    rerun = Path(sys.executable).parent / "rerun"
    print(f"  {rerun} {recording_dir}/*.rrd")
    return 0
