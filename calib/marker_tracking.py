"""Markers through a static capture: full searches of the first, middle and last frames, then
in the other frames only the neighbourhoods of what those found (a 1080p search costs about
25 ms, a window around a marker a few; the rig and the prints do not move during a capture,
but someone may walk past a print while the first frame is taken)."""

from __future__ import annotations

import dataclasses

import numpy as np

from calib.marker_model import ImageDetections, MarkerDetection

WINDOW_MARGIN = 0.5  # a window reaches this fraction of the marker's size beyond it
WINDOW_MIN_MARGIN_PX = 24


def detect_through_capture(detector, color_frames) -> tuple[ImageDetections, ...]:
    """detector: anything with detect(bgr) -> ImageDetections. The frames are searched whole
    where the full searches found nothing."""
    n_frames = len(color_frames)
    full = {k: detector.detect(color_frames[k]) for k in sorted({0, n_frames // 2, n_frames - 1})}
    shape = first_frame_shape(color_frames)
    windows = [_window(d.corners_px, shape) for d in _first_of_each_id(full.values())]

    def search(k: int) -> ImageDetections:
        if k in full:
            return full[k]
        if windows:
            return _detect_in_windows(detector, color_frames[k], windows)
        return detector.detect(color_frames[k])

    return tuple(search(k) for k in range(n_frames))


def _first_of_each_id(searches) -> list[MarkerDetection]:
    """Each marker id's detection in the earliest full search that found it."""
    first: dict[int, MarkerDetection] = {}
    for found in searches:
        for detection in found.detections:
            first.setdefault(detection.marker_id, detection)
    return list(first.values())


def first_frame_shape(color_frames) -> tuple[int, int]:
    return tuple(np.asarray(color_frames[0]).shape[:2])


def _window(corners_px: np.ndarray, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    lo, hi = corners_px.min(axis=0), corners_px.max(axis=0)
    margin = max(WINDOW_MARGIN * float((hi - lo).max()), WINDOW_MIN_MARGIN_PX)
    u0, v0 = np.floor(lo - margin).astype(int)
    u1, v1 = np.ceil(hi + margin).astype(int)
    height, width = shape
    return max(u0, 0), max(v0, 0), min(u1, width), min(v1, height)


def _detect_in_windows(detector, frame: np.ndarray, windows) -> ImageDetections:
    detections: dict[int, MarkerDetection] = {}
    rejected, duplicates = [], set()
    for u0, v0, u1, v1 in windows:
        found = detector.detect(np.ascontiguousarray(frame[v0:v1, u0:u1]))
        offset = np.array([u0, v0], dtype=np.float64)
        for detection in found.detections:
            shifted = dataclasses.replace(detection, corners_px=detection.corners_px + offset)
            other = detections.get(detection.marker_id)
            if other is not None and not np.allclose(other.corners_px, shifted.corners_px,
                                                     atol=2.0):
                duplicates.add(detection.marker_id)  # the same id at two places
            detections[detection.marker_id] = shifted
        rejected += [dataclasses.replace(r, corners_px=r.corners_px + offset)
                     for r in found.rejected]
        duplicates |= set(found.duplicate_ids)
    kept = tuple(d for i, d in sorted(detections.items()) if i not in duplicates)
    return ImageDetections(kept, tuple(rejected), tuple(sorted(duplicates)))
