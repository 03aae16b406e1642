"""Calibration markers as models: their corners in the marker frame, the LiveScan3D code, and
the detection results that both detectors (livescan_marker.py, aruco_marker.py) return.

Marker frame (the simulator's truth, capture/sim/scene.py `world_from_marker`): metres; origin
at the centre of the print's bounding box; +z out of the print towards the viewer; +y up the
print (the LiveScan3D notch at the bottom); +x to the right as seen from the front.

LiveScan3D banner (KINECT.md; LiveScan3D marker.cpp): vertices in marker units, 1 unit =
size_m / 2 with size_m the banner's printed width: notch apex (0, -1), bottom left
(-1, -5/3), top left (-1, 1), top right (1, 1), bottom right (1, -5/3). The banner's
bounding-box centre, (0, -1/3) units, is the frame's origin. Its code is the 3x3 grid of cells
inside [-0.6, 0.6]^2 units, read row by row from the top, white = 1: cells 0-3 are the id, most
significant bit first; cells 4-7 are their complement; cell 8 is 1 when cells 0-3 hold an even
number of ones. Any two codes differ in at least 3 cells.

Mirrored prints: the banner's outline is left-right symmetric, so a mirrored print has the
same corners and pose; only its code reads with the columns flipped. No valid code read
mirrored is a different valid code (ids 11 and 14 read the same either way), so the direct
reading is tried first and a mirrored reading never contradicts it. But one misread cell
turns a mirrored code into a direct one for two pairs: marker 1 with cell 0 misread reads as
a mirrored 3 (and 3 as a mirrored 1; 4 and 6 likewise), see `mirror_confusions`.

ArUco (OpenCV cv2.aruco): the four outer corners of the black square in OpenCV's order, top
left, top right, bottom right, bottom left as seen from the front; origin at the square's
centre, the same axes; size_m is the black square's side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# LiveScan3D marker.cpp (GetMarkerPoints), in kviz's corner order.
BANNER_VERTICES_UNITS = np.array(
    [[0.0, -1.0], [-1.0, -5 / 3], [-1.0, 1.0], [1.0, 1.0], [1.0, -5 / 3]])
BANNER_CENTRE_UNITS = np.array([0.0, -1 / 3])  # centre of the bounding box: the frame's origin
BANNER_WIDTH_UNITS = 2.0
APEX, BOTTOM_LEFT, TOP_LEFT, TOP_RIGHT, BOTTOM_RIGHT = range(5)
HULL_CORNERS = (BOTTOM_LEFT, TOP_LEFT, TOP_RIGHT, BOTTOM_RIGHT)

CODE_HALF_WIDTH_UNITS = 0.6  # the code square [-0.6, 0.6]^2
CODE_CELL_UNITS = 2 * CODE_HALF_WIDTH_UNITS / 3
# Cell centres row by row from the top, left to right as seen from the front: (9, 2) units.
CODE_CELL_CENTRES_UNITS = np.array(
    [[x, y] for y in (0.4, 0.0, -0.4) for x in (-0.4, 0.0, 0.4)])
N_ID_BITS = 4
MAX_LIVESCAN_ID = 2**N_ID_BITS - 1


@dataclass(frozen=True)
class MarkerDetection:
    marker_id: int
    corners_px: np.ndarray  # (n_corners, 2) float64 sub-pixel (u, v), in the model's order
    kind: str  # "livescan3d" or "aruco"
    mirrored: bool = False  # a mirrored print, read with the code mirrored


@dataclass(frozen=True)
class RejectedCandidate:
    corners_px: np.ndarray  # (k, 2) the candidate polygon
    reason: str  # one line


@dataclass(frozen=True)
class ImageDetections:
    detections: tuple[MarkerDetection, ...]
    rejected: tuple[RejectedCandidate, ...]
    duplicate_ids: tuple[int, ...]  # ids seen more than once: those detections are dropped

    def ids(self) -> list[int]:
        return sorted(d.marker_id for d in self.detections)

    def by_id(self, marker_id: int) -> MarkerDetection:
        return next(d for d in self.detections if d.marker_id == marker_id)


def livescan_model_corners_m(size_m: float) -> np.ndarray:
    """(5, 3) banner vertices in the marker frame (z = 0): apex, bottom left, top left, top
    right, bottom right; size_m is the banner's printed width."""
    corners = np.zeros((5, 3))
    corners[:, :2] = (BANNER_VERTICES_UNITS - BANNER_CENTRE_UNITS) * (size_m / BANNER_WIDTH_UNITS)
    return corners


def aruco_model_corners_m(size_m: float) -> np.ndarray:
    """(4, 3) ArUco square's corners in the marker frame (z = 0), OpenCV's order: top left,
    top right, bottom right, bottom left; size_m is the black square's side."""
    half = size_m / 2
    return np.array([[-half, half, 0.0], [half, half, 0.0], [half, -half, 0.0],
                     [-half, -half, 0.0]])


# --- The LiveScan3D code ----------------------------------------------------------------------


def livescan_code(marker_id: int) -> np.ndarray:
    """(9,) cells (white = 1) of a LiveScan3D marker, row by row from the top."""
    if not 0 <= marker_id <= MAX_LIVESCAN_ID:
        raise ValueError(f"LiveScan3D ids are 0..{MAX_LIVESCAN_ID}, got {marker_id}")
    id_bits = [(marker_id >> (N_ID_BITS - 1 - k)) & 1 for k in range(N_ID_BITS)]
    parity = 1 if sum(id_bits) % 2 == 0 else 0
    return np.array([*id_bits, *(1 - b for b in id_bits), parity], dtype=np.uint8)


def decode_livescan(cells: np.ndarray) -> tuple[int | None, str]:
    """(9,) cells -> (id, "") or (None, why the code is not valid)."""
    cells = np.asarray(cells, dtype=np.uint8).ravel()
    id_bits, check_bits = cells[:N_ID_BITS], cells[N_ID_BITS:2 * N_ID_BITS]
    if not np.array_equal(check_bits, 1 - id_bits):
        return None, "code fails the complement check"
    if cells[8] != (1 if id_bits.sum() % 2 == 0 else 0):
        return None, "parity check fails"
    return int(sum(int(b) << (N_ID_BITS - 1 - k) for k, b in enumerate(id_bits))), ""


def mirror_cells(cells: np.ndarray) -> np.ndarray:
    """The cells of a mirrored print (columns flipped), as read in the direct order."""
    return np.asarray(cells).reshape(3, 3)[:, ::-1].ravel()


def mirror_confusions() -> list[tuple[int, int]]:
    """(a, b): marker a with one cell misread reads as a mirrored marker b."""
    pairs = []
    for a in range(MAX_LIVESCAN_ID + 1):
        for b in range(MAX_LIVESCAN_ID + 1):
            distance = int((livescan_code(a) != mirror_cells(livescan_code(b))).sum())
            if distance == 1:
                pairs.append((a, b))
    return pairs


# --- Shared by both detectors -----------------------------------------------------------------


def drop_duplicate_ids(detections: list[MarkerDetection]
                       ) -> tuple[tuple[MarkerDetection, ...], tuple[int, ...]]:
    """An id seen at two places in one image is ambiguous: keep only ids seen once."""
    ids = [d.marker_id for d in detections]
    duplicates = tuple(sorted({i for i in ids if ids.count(i) > 1}))
    return tuple(d for d in detections if d.marker_id not in duplicates), duplicates
