"""`kviz import gist` on the real GIST recordings in ../shared/data/kinect2-gist."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from capture.gist import unwrap_minute_clock
from kviz.errors import KvizError
from kviz.gist_import import import_gist, import_walk
from kviz.manifest import Frame, RecordingState, TrackingStates, read_manifest, verify_files
from kviz.sensor_reader import read_skeletons
from kviz.vocabulary import TrackingState

RERUN = Path(sys.executable).parent / "rerun"


def independent_parse(path: Path):
    """numpy's own text parser, not kviz's: rows x (time, 25 x (index, x, y, z))."""
    table = np.loadtxt(path, ndmin=2)
    return table[:, 0], table[:, 1:].reshape(len(table), 25, 4)[:, :, 1:]


def uninitialised(positions_m):
    """Rows holding subnormal floats (|v| < 1e-300 and not 0) or values beyond 1 km."""
    v = np.abs(positions_m).reshape(len(positions_m), -1)
    return (((v > 0) & (v < 1e-300)) | (v > 1000)).any(axis=1)


@pytest.mark.slow
def test_every_walk_imports_faithfully(gist_root, tmp_path):
    imported = import_gist(gist_root, tmp_path / "gist")
    walks = sorted({p.parent for p in gist_root.rglob("*_SkeletonData*.csv")})
    assert [path.name for path, _ in imported] == [w.name for w in walks]
    garbage_rows_seen = 0
    written = []
    for (recording_dir, manifest), walk in zip(imported, walks, strict=True):
        assert manifest.state is RecordingState.COMPLETE and manifest.frame is Frame.WORLD
        verify_files(recording_dir, read_manifest(recording_dir))
        assert (recording_dir / "capture.rbl").stat().st_size > 0  # the capture layout
        sources = sorted(walk.glob("*_SkeletonData*.csv"))
        assert manifest.sensor_ids() == [f"K{p.stem[-1]}" for p in sources]
        for source in sources:
            sensor = f"K{source.stem[-1]}"
            entry = manifest.sensors[sensor]
            assert entry.tracking_states is TrackingStates.ABSENT_STORED_AS_TRACKED
            stream = read_skeletons(recording_dir / entry.file, sensor)
            raw_times_s, positions_m = independent_parse(source)
            assert stream.n_frames == len(raw_times_s) == entry.frames
            garbage = uninitialised(positions_m)
            garbage_rows_seen += int(garbage.sum())
            expected = positions_m[~garbage].astype(np.float32).astype(np.float64)
            np.testing.assert_array_equal(stream.positions_m[~garbage], expected)
            assert np.isnan(stream.positions_m[garbage]).all()
            assert (stream.states[~garbage] == TrackingState.TRACKED).all()
            assert (stream.states[garbage] == TrackingState.NOT_TRACKED).all()
            # the stored clock is the file's, unwrapped: same seconds modulo 60, increasing
            shift = stream.times_s - raw_times_s
            np.testing.assert_allclose(shift / 60.0, np.round(shift / 60.0), atol=1e-6)
            assert (np.diff(stream.times_s) > 0).all()
            written.append(str(recording_dir / entry.file))
        # the six sensors of a walk lie within seconds of each other on the unwrapped clock
        firsts = [manifest.sensors[s].t_first_s for s in manifest.sensor_ids()]
        assert max(firsts) - min(firsts) < 15.0
    assert garbage_rows_seen > 0  # the shipped data has them; they must not pass as joints
    result = subprocess.run([str(RERUN), "rrd", "verify", *written], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]


def test_minute_wrap_is_undone_consistently(gist_root, tmp_path):
    walk = gist_root / "human3_normal4"  # sensor 1 wraps at row 38; sensors 3-6 start after 0
    manifest = import_walk(walk, tmp_path / "walk")
    k1 = read_skeletons(tmp_path / "walk" / "K1.rrd")
    assert np.all(np.diff(k1.times_s) > 0)
    assert k1.times_s[0] == pytest.approx(58.74, abs=0.01)
    assert manifest.sensors["K3"].t_first_s == pytest.approx(60.26, abs=0.01)
    assert manifest.sensors["K6"].t_last_s - manifest.sensors["K1"].t_first_s < 10


def test_unwrap_places_times_near_the_reference():
    raw = np.array([59.9, 59.95, 0.01, 0.05])
    np.testing.assert_allclose(unwrap_minute_clock(raw, 59.0), [59.9, 59.95, 60.01, 60.05])
    np.testing.assert_allclose(unwrap_minute_clock(np.array([0.5, 0.6]), 58.0), [60.5, 60.6])
    np.testing.assert_allclose(unwrap_minute_clock(np.array([12.0, 12.1]), 11.0), [12.0, 12.1])


def copy_walk(gist_walk, tmp_path) -> Path:
    copy = tmp_path / "source" / gist_walk.name
    shutil.copytree(gist_walk, copy)
    for path in copy.iterdir():
        path.chmod(0o644)
    return copy


@pytest.mark.parametrize(
    "corrupt, fault",
    [
        (lambda fields: fields[:-1], "100 fields, expected 101"),
        (lambda fields: [fields[0], "abc", *fields[2:]], "not a number"),
        (lambda fields: [fields[0], "3.0", *fields[2:]], "joint indices are not 0..24"),
        (lambda fields: [fields[0], fields[1], "nan", *fields[3:]], "a value is not finite"),
    ],
)
def test_malformed_row_names_file_and_line(gist_walk, tmp_path, corrupt, fault):
    source = copy_walk(gist_walk, tmp_path)
    path = source / f"{gist_walk.name}_SkeletonData3.csv"
    lines = path.read_text().splitlines()
    lines[4] = "\t".join(corrupt(lines[4].split("\t")))
    path.write_text("\n".join(lines) + "\n")
    target = tmp_path / "store" / "walk"
    with pytest.raises(KvizError, match=rf"^{path}:5: {fault}"):
        import_walk(source, target)
    assert not target.exists()
    assert not any((tmp_path / "store").iterdir()) if (tmp_path / "store").exists() else True


def test_time_going_backwards_is_an_error(gist_walk, tmp_path):
    source = copy_walk(gist_walk, tmp_path)
    path = source / f"{gist_walk.name}_SkeletonData2.csv"
    lines = path.read_text().splitlines()
    lines[9], lines[10] = lines[10], lines[9]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(KvizError, match=rf"{path}:11: time does not increase"):
        import_walk(source, tmp_path / "walk")


def test_existing_recording_is_never_overwritten(gist_walk, imported_walk, tmp_path):
    before = {p.name: p.read_bytes() for p in imported_walk.iterdir()}
    with pytest.raises(KvizError, match="exists and is not empty"):
        import_walk(gist_walk, imported_walk)
    assert {p.name: p.read_bytes() for p in imported_walk.iterdir()} == before


def test_folder_of_walks_refuses_before_importing_anything(gist_root, gist_walk, tmp_path):
    source = tmp_path / "walks"
    for name in ("human1_normal1", "human1_normal2"):
        shutil.copytree(gist_root / name, source / name)
    out = tmp_path / "out"
    (out / "human1_normal2").mkdir(parents=True)
    (out / "human1_normal2" / "K1.rrd").write_bytes(b"keep me")
    with pytest.raises(KvizError, match="human1_normal2: exists and is not empty"):
        import_gist(source, out)
    assert sorted(p.name for p in out.iterdir()) == ["human1_normal2"]
    assert (out / "human1_normal2" / "K1.rrd").read_bytes() == b"keep me"


def test_not_a_gist_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(KvizError, match="no GIST walk folders"):
        import_gist(tmp_path / "empty", tmp_path / "out")
