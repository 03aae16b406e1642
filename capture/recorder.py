"""One client's recording: exactly the frames stamped in [t_start, t_stop] (server time),
taken from the last seconds kept in the ring buffer and from live frames, written to the
sensor's local `.rrd` as they become final.

A frame becomes final `commit_delay_s` after its stamp: a stop command that arrives up to that
late (the network, a busy server) still ends the file at t_stop exactly. Written data are
flushed to disk every commit, so a client killed mid-recording leaves a file holding all but
its last `commit_delay_s` + one commit interval of frames; `salvage` turns that footer-less
file into a readable one and marks it partial (capture.client does so when it restarts).

Beside the `.rrd`, `<sensor>.state.json` says what the file is: recording, complete or
partial, with its frame count and first/last stamps.
"""

from __future__ import annotations

import json
import math
import threading
import warnings
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from capture.frames import SensorFrame
from kviz.files import write_text_atomically
from kviz.sensor_writer import SensorRrdWriter

RING_BUFFER_S = 2.0
COMMIT_DELAY_S = 0.6  # the command delays the issue asks to absorb reach 0.5 s


class RingBuffer:
    """The last RING_BUFFER_S seconds of stamped frames (server time), oldest first."""

    def __init__(self, span_s: float = RING_BUFFER_S):
        self.span_s = span_s
        self._frames: deque[tuple[float, SensorFrame]] = deque()
        self._lock = threading.Lock()

    def append(self, server_s: float, frame: SensorFrame) -> None:
        with self._lock:
            self._frames.append((server_s, frame))
            while self._frames and self._frames[0][0] < server_s - self.span_s:
                self._frames.popleft()

    def since(self, server_s: float) -> list[tuple[float, SensorFrame]]:
        with self._lock:
            return [(t, f) for t, f in self._frames if t >= server_s]

    def __len__(self) -> int:
        return len(self._frames)


@dataclass
class RecordingStatus:
    recording: str
    sensor_id: str
    state: str  # recording | complete | partial
    frames: int = 0
    first_frame_server_s: float | None = None
    last_frame_server_s: float | None = None
    t_start_s: float | None = None
    t_stop_s: float | None = None
    note: str | None = None


def state_path(rrd_path: Path) -> Path:
    return rrd_path.with_suffix(".state.json")


def write_status(rrd_path: Path, status: RecordingStatus) -> None:
    write_text_atomically(state_path(rrd_path), json.dumps(asdict(status), indent=2) + "\n")


def read_status(rrd_path: Path) -> RecordingStatus:
    return RecordingStatus(**json.loads(state_path(rrd_path).read_text()))


class Recorder:
    """Fed stamped frames (from the acquisition thread), committed by `commit_due` (from the
    writer thread). Thread-safe."""

    def __init__(self, path: Path, sensor_id: str, recording: str, recording_id: str,
                 t_start_s: float, commit_delay_s: float = COMMIT_DELAY_S):
        self.path = Path(path)
        self.commit_delay_s = commit_delay_s
        self.status = RecordingStatus(recording, sensor_id, "recording", t_start_s=t_start_s)
        self._t_stop_s = math.inf
        self._pending: deque[tuple[float, SensorFrame]] = deque()
        self._lock = threading.Lock()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = SensorRrdWriter(self.path, sensor_id, recording_id,
                                       recording_name=Path(recording).name)
        write_status(self.path, self.status)
        self.finished = False

    def offer(self, server_s: float, frame: SensorFrame) -> None:
        with self._lock:
            if self.status.t_start_s <= server_s <= self._t_stop_s:
                self._pending.append((server_s, frame))

    def stop(self, t_stop_s: float) -> None:
        with self._lock:
            self._t_stop_s = t_stop_s
            self.status.t_stop_s = t_stop_s
            self._pending = deque((t, f) for t, f in self._pending if t <= t_stop_s)

    def commit_due(self, now_server_s: float) -> bool:
        """Writes the frames that became final; closes the file once past t_stop. True when
        the recording is finished."""
        horizon_s = now_server_s - self.commit_delay_s
        with self._lock:
            due = []
            while self._pending and self._pending[0][0] <= horizon_s:
                due.append(self._pending.popleft())
            done = horizon_s > self._t_stop_s
        if due:
            self._write(due)
        if done and not self.finished:
            self._close("complete")
        return self.finished

    def abandon(self, note: str) -> None:
        """Ends the file now (the client is shutting down): what was written is kept."""
        if not self.finished:
            self._close("partial", note)

    def _write(self, due: list[tuple[float, SensorFrame]]) -> None:
        times_s = np.array([t for t, _ in due])
        self._writer.write_skeletons(times_s, np.stack([f.joints_m for _, f in due]),
                                     np.stack([f.tracking_states for _, f in due]))
        for t, frame in due:
            if frame.depth_mm is not None:
                self._writer.log_depth(t, frame.depth_mm)
            if frame.body_index is not None:
                self._writer.log_body_index(t, frame.body_index)
            if frame.color_jpeg is not None:
                self._writer.log_color_jpeg(t, frame.color_jpeg)
        self._writer.flush()
        status = self.status
        status.frames += len(due)
        if status.first_frame_server_s is None:
            status.first_frame_server_s = float(times_s[0])
        status.last_frame_server_s = float(times_s[-1])
        write_status(self.path, status)

    def _close(self, state: str, note: str | None = None) -> None:
        self._writer.close()
        self.status.state = state
        self.status.note = note
        write_status(self.path, self.status)
        self.finished = True


def salvage(rrd_path: Path) -> RecordingStatus:
    """A recording its client never closed (killed, crashed): the readable part of the file
    (everything flushed before the end) becomes `<sensor>.rrd`, the raw file is kept beside
    it as `<sensor>.rrd.unclosed`, and the status says partial."""
    from rerun.chunk import RrdReader

    from kviz.layout import APPLICATION_ID

    rrd_path = Path(rrd_path)
    status = read_status(rrd_path)
    raw = rrd_path.with_name(rrd_path.name + ".unclosed")
    if not raw.exists():
        rrd_path.rename(raw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer": known, that is why we are here
        reader = RrdReader(raw)
        recording_id = reader.recordings()[0].recording_id
        store = reader.stream().collect()
    staging = rrd_path.with_name(f".{rrd_path.name}.salvage")
    store.write_rrd(staging, application_id=APPLICATION_ID, recording_id=recording_id)
    staging.replace(rrd_path)
    status.state = "partial"
    status.note = (f"the client stopped during the recording; the frames flushed before that "
                   f"were kept ({status.frames} counted at the last flush)")
    write_status(rrd_path, status)
    return status
