"""Reading the GIST six-Kinect-v2 skeleton files (Jun et al. 2020, IEEE Access 8:139881).

Format (shared/data/kinect2-gist/README.md): whitespace-separated, one row per frame: time in
seconds, then 25 groups of (joint index, x, y, z) in metres, joints in Kinect JointType order.
`<walk>_SkeletonData<n>.csv` is sensor n of the walk. The files carry no tracking states.

The time column is the seconds field of the capture computer's clock: it wraps from 59.99 to 0
once a minute (8 of the 240 shipped files do, e.g. human3_normal4 sensor 1 at row 38). kviz
unwraps it with a 60-s period, the same way for every file of a walk, so a walk's sensors stay
on one clock.

The last row or two of some files hold uninitialised memory, not measurements: subnormal floats
such as 6.9e-310 beside values that cannot be coordinates (1.6e+267, or the row's own time
stamp), 8 of the 240 files. Such a row is kept (the frame exists) with all 25 joints missing
(NaN): one garbage value makes the rest of its row untrustworthy.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kviz.errors import KvizError, file_error
from kviz.vocabulary import N_JOINTS, sensor_id

_FIELDS_PER_ROW = 1 + 4 * N_JOINTS
_FILE_NAME = re.compile(r"(?P<walk>.+)_SkeletonData(?P<number>[1-9][0-9]?)\.csv")
CLOCK_WRAP_S = 60.0
# Beyond this a coordinate is not a position in a gait lab.
MAX_PLAUSIBLE_COORDINATE_M = 100.0
# Kinect coordinates are metres with about 1e-6 m resolution: nonzero values below this are
# subnormal-range garbage, not positions.
MIN_PLAUSIBLE_NONZERO_M = 1e-30


@dataclass(frozen=True)
class GistSkeletonFile:
    path: Path
    sensor_id: str
    raw_times_s: np.ndarray  # (n_rows,) as written in the file (wrapping each minute)
    positions_m: np.ndarray  # (n_rows, 25, 3) float64, the dataset's floor frame (Z up)
    garbage_rows: np.ndarray  # (n_rows,) bool: uninitialised values, positions set to NaN


@dataclass(frozen=True)
class GistWalk:
    name: str
    folder: Path
    files: tuple[GistSkeletonFile, ...]  # in sensor order
    times_s: tuple[np.ndarray, ...]  # per file, unwrapped onto one clock for the walk


def sensor_files(folder: Path) -> dict[str, Path]:
    """Sensor id -> file for the `*_SkeletonData<n>.csv` files in one walk folder."""
    found: dict[int, Path] = {}
    for path in Path(folder).iterdir():
        match = _FILE_NAME.fullmatch(path.name)
        if match and path.is_file():
            found[int(match.group("number"))] = path
    return {sensor_id(number): found[number] for number in sorted(found)}


def is_walk_folder(folder: Path) -> bool:
    return Path(folder).is_dir() and bool(sensor_files(folder))


def read_skeleton_file(path: Path, sensor: str) -> GistSkeletonFile:
    """Parse one file. A malformed row is a KvizError naming the file and the line."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise file_error(path, f"unreadable ({error})") from None
    rows = []
    for line_number, line in enumerate(text.splitlines(), start=1):
        if line.strip():
            rows.append(_parse_row(line, path, line_number))
    if not rows:
        raise file_error(path, "no skeleton rows")
    table = np.array(rows)
    positions_m = table[:, 1:].reshape(len(rows), N_JOINTS, 4)[:, :, 1:].copy()
    garbage = garbage_rows(positions_m)
    positions_m[garbage] = np.nan
    return GistSkeletonFile(
        path=path,
        sensor_id=sensor,
        raw_times_s=table[:, 0].copy(),
        positions_m=positions_m,
        garbage_rows=garbage,
    )


def garbage_rows(positions_m: np.ndarray) -> np.ndarray:
    """(n, 25, 3) -> (n,) True where any coordinate is uninitialised memory."""
    magnitude = np.abs(positions_m)
    implausible = (magnitude > MAX_PLAUSIBLE_COORDINATE_M) | (
        (magnitude < MIN_PLAUSIBLE_NONZERO_M) & (magnitude > 0)
    )
    return implausible.reshape(len(positions_m), -1).any(axis=1)


def _parse_row(line: str, path: Path, line_number: int) -> list[float]:
    where = f"{path}:{line_number}"
    fields = line.split()
    if len(fields) != _FIELDS_PER_ROW:
        raise KvizError(f"{where}: {len(fields)} fields, expected {_FIELDS_PER_ROW}")
    try:
        values = [float(field) for field in fields]
    except ValueError as error:
        raise KvizError(f"{where}: not a number ({error})") from None
    if not all(np.isfinite(values)):
        raise KvizError(f"{where}: a value is not finite")
    joint_indices = values[1::4]
    if joint_indices != [float(j) for j in range(N_JOINTS)]:
        raise KvizError(f"{where}: joint indices are not 0..24 in order")
    return values


def unwrap_minute_clock(raw_times_s: np.ndarray, reference_s: float) -> np.ndarray:
    """Undo the once-a-minute wrap of a file's times and place them within 30 s of a walk's
    reference time (the first time of its first file)."""
    times = np.asarray(raw_times_s, dtype=np.float64)
    wraps = np.concatenate([[0], np.cumsum(np.diff(times) < -CLOCK_WRAP_S / 2)])
    times = times + CLOCK_WRAP_S * wraps
    shift = np.round((reference_s - times[0]) / CLOCK_WRAP_S) * CLOCK_WRAP_S
    return times + shift


def read_walk(folder: Path) -> GistWalk:
    folder = Path(folder)
    by_sensor = sensor_files(folder)
    if not by_sensor:
        raise file_error(folder, "no *_SkeletonData<n>.csv files: not a GIST walk folder")
    files = tuple(read_skeleton_file(path, sid) for sid, path in by_sensor.items())
    reference_s = float(files[0].raw_times_s[0])
    times = tuple(unwrap_minute_clock(f.raw_times_s, reference_s) for f in files)
    for gist_file, file_times in zip(files, times, strict=True):
        steps = np.diff(file_times)
        if np.any(steps <= 0):
            row = int(np.argmax(steps <= 0)) + 2
            raise KvizError(f"{gist_file.path}:{row}: time does not increase")
    return GistWalk(name=folder.name, folder=folder, files=files, times_s=times)
