"""ArUco markers in colour images, by OpenCV's cv2.aruco.ArucoDetector (OpenCV >= 4.7 API,
as in 5.x: ArucoDetector(dictionary, DetectorParameters).detectMarkers(image)).

Conventions (marker_model.py): images are unmirrored; `corners_px` are (4, 2) in OpenCV's
order, top left, top right, bottom right, bottom left of the marker as seen from the front
(clockwise on screen).

Sub-pixel corners (`corner_refinement`): "edges" (the default) starts from OpenCV's "subpix"
corners and fits each outer side of the black square as a line to sub-pixel edge points, as
for the LiveScan3D banner, intersecting neighbours. OpenCV's own methods are biased on
blurred images: cv2.cornerSubPix ("subpix") pulls a blurred corner about 0.15 px inwards
(the rounded corner's gradients), "contour" fits the dark pixels' contour, about 0.5 px
inside the edge (measured on rendered markers, tests/test_marker_detection.py).

Mirrored prints (optional, `read_mirrored`): the image is also searched flipped left-right; a
marker found only there is a mirrored print. Its corners are mapped back and reordered so that
they are again the print's top left, top right, bottom right, bottom left on screen. ArUco
dictionaries are not designed to keep mirror images apart, so a mirrored reading where the
direct one found a marker is ignored.
"""

from __future__ import annotations

import cv2
import numpy as np

from calib.livescan_marker import grey_image, refine_polygon_corners
from calib.marker_model import (
    ImageDetections,
    MarkerDetection,
    RejectedCandidate,
    drop_duplicate_ids,
)

CORNER_REFINEMENT = {"edges": cv2.aruco.CORNER_REFINE_SUBPIX,
                     "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
                     "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
                     "none": cv2.aruco.CORNER_REFINE_NONE}
# Corners of a marker read in the left-right flipped image, in the order that makes them the
# print's top left, top right, bottom right, bottom left on screen again.
MIRRORED_ORDER = [1, 0, 3, 2]


class ArucoDetector:
    """Finds ArUco markers of one dictionary: `detect(bgr)` -> ImageDetections.

    dictionary: a cv2.aruco predefined dictionary's name, e.g. "DICT_4X4_50".
    corner_refinement: "edges" (default), "subpix", "contour" or "none".
    refinement_window_px: half size of the sub-pixel search window (OpenCV's default 5).
    """

    def __init__(self, dictionary: str = "DICT_4X4_50", corner_refinement: str = "edges",
                 refinement_window_px: int = 5, read_mirrored: bool = False):
        if not dictionary.startswith("DICT_") or not hasattr(cv2.aruco, dictionary):
            raise ValueError(f"unknown ArUco dictionary {dictionary!r}")
        if corner_refinement not in CORNER_REFINEMENT:
            raise ValueError(f"corner_refinement is one of {sorted(CORNER_REFINEMENT)}, "
                             f"got {corner_refinement!r}")
        self.dictionary = dictionary
        self.corner_refinement = corner_refinement
        self.refinement_window_px = refinement_window_px
        self.read_mirrored = read_mirrored
        parameters = cv2.aruco.DetectorParameters()
        parameters.cornerRefinementMethod = CORNER_REFINEMENT[corner_refinement]
        parameters.cornerRefinementWinSize = refinement_window_px
        self._detector = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), parameters)

    def detect(self, bgr: np.ndarray) -> ImageDetections:
        """(h, w, 3) BGR or (h, w) grey image, uint8 -> the markers it shows."""
        grey = _grey_u8(bgr)
        detections, rejected = self._read(grey)
        if self.read_mirrored:
            detections += [found for found in self._read_mirrored(grey)
                           if not any(_overlaps(found.corners_px, d.corners_px)
                                      for d in detections)]
        if self.corner_refinement == "edges":
            grey_float = grey_image(grey)
            detections = [_refined(grey_float, d) for d in detections]
        kept, duplicates = drop_duplicate_ids(detections)
        return ImageDetections(kept, tuple(rejected), duplicates)

    def _read_mirrored(self, grey: np.ndarray) -> list[MarkerDetection]:
        """Markers found in the flipped image, their corners mapped back and reordered."""
        found, _ = self._read(np.ascontiguousarray(grey[:, ::-1]))
        mirrored = []
        for detection in found:
            corners = detection.corners_px.copy()
            corners[:, 0] = grey.shape[1] - 1 - corners[:, 0]
            mirrored.append(MarkerDetection(detection.marker_id, corners[MIRRORED_ORDER],
                                            "aruco", mirrored=True))
        return mirrored

    def _read(self, grey: np.ndarray) -> tuple[list[MarkerDetection], list[RejectedCandidate]]:
        corners, ids, rejected = self._detector.detectMarkers(grey)
        detections = [MarkerDetection(int(i), np.asarray(c, dtype=np.float64).reshape(4, 2),
                                      "aruco")
                      for c, i in zip(corners, ids.ravel() if ids is not None else [],
                                      strict=True)]
        failed = [RejectedCandidate(np.asarray(c, dtype=np.float64).reshape(-1, 2),
                                    f"no {self.dictionary} code inside the square")
                  for c in rejected]
        return detections, failed


def _refined(grey: np.ndarray, detection: MarkerDetection) -> MarkerDetection:
    """The corners from the square's four edge lines, in bands of 0.1 then 0.06 of its side
    (inside: the one-bit black border, 1/6 of the side for 4x4 codes); OpenCV's corners when
    a side shows no clear edge."""
    side_px = float(np.mean(np.linalg.norm(
        detection.corners_px - np.roll(detection.corners_px, -1, axis=0), axis=1)))
    corners = refine_polygon_corners(grey, detection.corners_px, (
        float(np.clip(0.1 * side_px, 2.5, 10.0)), float(np.clip(0.06 * side_px, 2.5, 5.0))))
    if corners is None:
        return detection
    return MarkerDetection(detection.marker_id, corners, detection.kind, detection.mirrored)


def _grey_u8(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (h, w, 3) BGR or (h, w) grey image, got {image.shape}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def _overlaps(corners_a: np.ndarray, corners_b: np.ndarray) -> bool:
    """Whether one quadrilateral's centre lies inside the other."""
    centre = corners_a.mean(axis=0)
    return cv2.pointPolygonTest(corners_b.astype(np.float32), tuple(map(float, centre)),
                                False) >= 0
