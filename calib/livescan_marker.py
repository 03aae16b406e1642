"""LiveScan3D banner markers in colour images: candidates, sub-pixel corners, the code.

Conventions (marker_model.py): images are unmirrored, pixels (u, v) with the centre of the
top-left pixel at (0, 0). A print facing the camera shows its corners clockwise on screen;
`corners_px` are (5, 2) in the model's order: notch apex, bottom left, top left, top right,
bottom right.

Steps (the candidate rule is LiveScan3D's, marker.cpp; the rest is kviz's):
1. Binarise the grey image (marker.cpp: grey < 120; Otsu and adaptive thresholds are options,
   for uneven light), take the outer contours, approximate each by approxPolyDP with
   0.12 sqrt(area) (marker.cpp) and keep those of at least `min_area_px` (marker.cpp: 100).
2. A candidate is a non-convex 5-gon whose convex hull has 4 vertices; the vertex off the hull
   is the notch apex (marker.cpp). The others follow clockwise on screen.
3. Sub-pixel corners: each of the five sides is fitted as a line to edge points (the mid-level
   crossing of grey profiles across the side), and adjacent lines are intersected.
4. The code: a homography from marker units to the image through the four hull corners; each
   code cell's mean grey (a patch in its middle) is compared with the midpoint between the
   banner's black and the paper's white (inside the notch). Direct reading first, then the
   mirrored one (marker_model.py says why that order is safe).

Failed candidates are returned as `RejectedCandidate` with a one-line reason; an id found at
two places is dropped and listed in `duplicate_ids`.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.ndimage import map_coordinates

from calib.marker_model import (
    BANNER_VERTICES_UNITS,
    BOTTOM_LEFT,
    BOTTOM_RIGHT,
    CODE_CELL_CENTRES_UNITS,
    CODE_CELL_UNITS,
    HULL_CORNERS,
    TOP_LEFT,
    TOP_RIGHT,
    ImageDetections,
    MarkerDetection,
    RejectedCandidate,
    decode_livescan,
    drop_duplicate_ids,
    mirror_cells,
)

LIVESCAN_GREY_THRESHOLD = 120  # marker.cpp
# Binarisations tried in turn: the image's own Otsu level, then the adaptive one. marker.cpp's
# fixed 120 (LIVESCAN_GREY_THRESHOLD) is not among them: a dim print's paper can sit at it (121
# DN for K5's marker 3 on the simulated avenue's seed 101, where 120 shredded the margin and the
# adaptive level joined the banner to its board's edge, and the rig could not be calibrated),
# and Otsu's level costs less to try (24.9 against 26.1 ms a 1080p frame, both with adaptive).
DEFAULT_THRESHOLDS = ("otsu", "adaptive")
LIVESCAN_APPROX_FACTOR = 0.12  # marker.cpp: approxPolyDP epsilon = 0.12 sqrt(contour area)
LIVESCAN_MIN_AREA_PX = 100.0  # marker.cpp

# Where the levels are read, in marker units: the banner's black between the code square and
# the outline, and the paper's white inside the notch (always part of the print).
BLACK_SAMPLES_UNITS = np.array([[-0.8, 0.8], [0.0, 0.8], [0.8, 0.8], [-0.8, 0.0], [0.8, 0.0],
                                [-0.8, -0.4], [0.8, -0.4]])
WHITE_SAMPLES_UNITS = np.array([[0.0, -1.35], [-0.3, -1.45], [0.3, -1.45]])
PATCH_HALF_UNITS = 0.1  # half the side of the averaged patch: the middle half of a cell


class LiveScanDetector:
    """Finds LiveScan3D banners: `detect(bgr)` -> ImageDetections.

    thresholds: binarisations tried in turn, each an int (grey < it is dark), "otsu" or
        "adaptive" (dark = below the local mean by `adaptive_offset_dn`, in windows of
        `adaptive_block_fraction` of the image's smaller side); candidates found by several are
        kept once.
    min_contrast_dn: the paper must be this much brighter than the banner's black.
    mirrored_min_margin: a mirrored reading is accepted only when every cell lies at least this
        fraction of the black-white contrast away from the midpoint (one misread cell can turn
        some codes into another's mirror image).
    min_cell_px: smaller code cells are not read.
    border_margin_px: candidates with a vertex this close to the image border may be cut off.
    max_apex_residual_units: the notch apex must lie this close to where the four hull corners
        put it (0.05 units at most on the real photos; polygons merged with other dark things
        lie farther off).
    """

    def __init__(self, thresholds: tuple[int | str, ...] = DEFAULT_THRESHOLDS,
                 min_area_px: float = LIVESCAN_MIN_AREA_PX,
                 approx_factor: float = LIVESCAN_APPROX_FACTOR,
                 adaptive_block_fraction: float = 0.08, adaptive_offset_dn: float = 10.0,
                 min_contrast_dn: float = 30.0, read_mirrored: bool = True,
                 mirrored_min_margin: float = 0.2, min_cell_px: float = 2.5,
                 border_margin_px: float = 2.0, max_apex_residual_units: float = 0.15):
        for method in thresholds:
            if not isinstance(method, int | np.integer) and method not in ("otsu", "adaptive"):
                raise ValueError(f"thresholds are ints, 'otsu' or 'adaptive', got {method!r}")
        self.thresholds = tuple(thresholds)
        self.min_area_px = min_area_px
        self.approx_factor = approx_factor
        self.adaptive_block_fraction = adaptive_block_fraction
        self.adaptive_offset_dn = adaptive_offset_dn
        self.min_contrast_dn = min_contrast_dn
        self.read_mirrored = read_mirrored
        self.mirrored_min_margin = mirrored_min_margin
        self.min_cell_px = min_cell_px
        self.border_margin_px = border_margin_px
        self.max_apex_residual_units = max_apex_residual_units

    def detect(self, bgr: np.ndarray) -> ImageDetections:
        """(h, w, 3) BGR or (h, w) grey image, uint8 -> the banners it shows."""
        grey = grey_image(bgr)
        grey_u8 = np.clip(grey + 0.5, 0, 255).astype(np.uint8)
        results: list[MarkerDetection | RejectedCandidate] = []
        for method in self.thresholds:
            dark = self._binarise(grey_u8, method)
            for polygon in banner_candidates(dark, self.min_area_px, self.approx_factor):
                if _read_already(results, polygon):
                    continue  # an earlier threshold decoded this banner: fit it once
                result = self._read_candidate(grey, polygon)
                _merge(results, result)
        detections = [r for r in results if isinstance(r, MarkerDetection)]
        rejected = tuple(r for r in results if isinstance(r, RejectedCandidate))
        kept, duplicates = drop_duplicate_ids(detections)
        return ImageDetections(kept, rejected, duplicates)

    def _binarise(self, grey_u8: np.ndarray, method: int | str) -> np.ndarray:
        if method == "otsu":
            _, dark = cv2.threshold(grey_u8, 0, 1, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
            return dark
        if method == "adaptive":
            block = int(self.adaptive_block_fraction * min(grey_u8.shape)) // 2 * 2 + 1
            return cv2.adaptiveThreshold(grey_u8, 1, cv2.ADAPTIVE_THRESH_MEAN_C,
                                         cv2.THRESH_BINARY_INV, max(block, 3),
                                         self.adaptive_offset_dn)
        return (grey_u8 < method).astype(np.uint8)

    def _read_candidate(self, grey: np.ndarray, polygon: np.ndarray
                        ) -> MarkerDetection | RejectedCandidate:
        height, width = grey.shape
        margin = self.border_margin_px
        if ((polygon < margin).any() or (polygon[:, 0] > width - 1 - margin).any()
                or (polygon[:, 1] > height - 1 - margin).any()):
            return RejectedCandidate(polygon, "touches the image border (may be cut off)")
        corners = refine_banner_corners(grey, polygon)
        if corners is None:
            return RejectedCandidate(polygon, "its sides are not straight edges")
        apex_off_units = apex_residual_units(corners)
        if apex_off_units > self.max_apex_residual_units:
            return RejectedCandidate(corners, f"not a banner's shape: its notch apex lies "
                                              f"{apex_off_units:.2f} units off")
        if banner_unit_px(corners) * CODE_CELL_UNITS < self.min_cell_px:
            return RejectedCandidate(corners, f"code cells under {self.min_cell_px} px")
        values, black, white = read_code_cells(grey, corners)
        if white - black < self.min_contrast_dn:
            return RejectedCandidate(
                corners, f"paper only {white - black:.0f} DN brighter than the banner")
        return self._decode(corners, values, (black + white) / 2, white - black)

    def _decode(self, corners, values, midpoint, contrast) -> MarkerDetection | RejectedCandidate:
        cells = (values > midpoint).astype(np.uint8)
        marker_id, reason = decode_livescan(cells)
        if marker_id is not None:
            return MarkerDetection(marker_id, corners, "livescan3d")
        if not self.read_mirrored:
            return RejectedCandidate(corners, reason)
        mirrored_id, _ = decode_livescan(mirror_cells(cells))
        if mirrored_id is None:
            return RejectedCandidate(corners, f"{reason} (read directly and mirrored)")
        margins = np.abs(values - midpoint) / contrast
        if margins.min() < self.mirrored_min_margin:
            return RejectedCandidate(corners, f"{reason}; mirrored it reads {mirrored_id}, but "
                                              f"cell {int(margins.argmin())} is ambiguous")
        return MarkerDetection(mirrored_id, corners, "livescan3d", mirrored=True)


def _read_already(results: list, polygon: np.ndarray) -> bool:
    """A banner an earlier threshold found and decoded: fitting its corners again (half of a
    frame's detection time, bench/calibration_speed.py) would rarely change them."""
    return any(isinstance(r, MarkerDetection) and _overlap(r.corners_px, polygon.astype(float))
               for r in results)


def _merge(results: list, result) -> None:
    """Add a candidate unless another threshold found one at the same place (one's centre
    inside the other): of the two, a detection beats a rejection, then the truer banner shape
    (the smaller apex residual) wins."""
    for k, other in enumerate(results):
        if _overlap(other.corners_px, result.corners_px):
            if _preference(result) < _preference(other):
                results[k] = result
            return
    results.append(result)


def _preference(result) -> tuple[int, float]:
    return (0 if isinstance(result, MarkerDetection) else 1, apex_residual_units(
        result.corners_px) if len(result.corners_px) == 5 else np.inf)


def _overlap(corners_a: np.ndarray, corners_b: np.ndarray) -> bool:
    def inside(points, polygon):
        centre = tuple(float(c) for c in points.mean(axis=0))
        return cv2.pointPolygonTest(polygon.astype(np.float32), centre, False) >= 0
    return inside(corners_a, corners_b) or inside(corners_b, corners_a)


def grey_image(image: np.ndarray) -> np.ndarray:
    """(h, w) float32 luma (ITU-R BT.601, as cv2.COLOR_BGR2GRAY) of a BGR or grey image."""
    image = np.asarray(image)
    if image.ndim == 2:
        return image.astype(np.float32)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (h, w, 3) BGR or (h, w) grey image, got {image.shape}")
    return image.astype(np.float32) @ np.array([0.114, 0.587, 0.299], dtype=np.float32)


# --- Candidates ---------------------------------------------------------------------------------


def banner_candidates(dark: np.ndarray, min_area_px: float, approx_factor: float
                      ) -> list[np.ndarray]:
    """(5, 2) polygons in the model's corner order from a binary image (1 = dark): outer
    contours that approximate to a non-convex 5-gon whose hull has 4 vertices (marker.cpp)."""
    contours, hierarchy = cv2.findContours(dark, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    candidates = []
    for contour, links in zip(contours, hierarchy[0] if hierarchy is not None else [],
                              strict=True):
        if links[3] != -1:  # a hole's boundary, not a dark region's outline
            continue
        area = cv2.contourArea(contour)
        if area < min_area_px:
            continue
        polygon = cv2.approxPolyDP(contour, approx_factor * np.sqrt(area), True)
        if len(polygon) != 5 or cv2.isContourConvex(polygon):
            continue
        hull = cv2.convexHull(polygon, returnPoints=False).ravel()
        if len(hull) != 4:
            continue
        apex = next(i for i in range(5) if i not in hull)
        candidates.append(order_banner_vertices(polygon[:, 0, :].astype(np.float64), apex))
    return candidates


def order_banner_vertices(polygon: np.ndarray, apex: int) -> np.ndarray:
    """The apex first, then the others clockwise on screen (v points down): bottom left, top
    left, top right, bottom right of a print facing the camera."""
    ordered = np.roll(polygon, -apex, axis=0)
    u, v = ordered[:, 0], ordered[:, 1]
    if (u * np.roll(v, -1) - np.roll(u, -1) * v).sum() < 0:  # counter-clockwise on screen
        ordered = np.concatenate([ordered[:1], ordered[1:][::-1]])
    return ordered


def banner_unit_px(corners: np.ndarray) -> float:
    """About how many pixels one marker unit spans (the banner is 2 units wide)."""
    top = np.linalg.norm(corners[TOP_RIGHT] - corners[TOP_LEFT])
    bottom = np.linalg.norm(corners[BOTTOM_RIGHT] - corners[BOTTOM_LEFT])
    return float(top + bottom) / 4


# --- Sub-pixel corners --------------------------------------------------------------------------

PROFILE_STEP_PX = 0.2
END_WINDOW_PX = 1.0  # the levels on either side of an edge: the profile's outer pixel
SIDE_SPAN = (0.2, 0.8)  # the part of a side sampled: clear of the other sides near corners


def refine_banner_corners(grey: np.ndarray, corners: np.ndarray) -> np.ndarray | None:
    """(5, 2) banner corners from its five sides' lines: first in a band of 0.15 units either
    side of the rough polygon, then of 0.1 units around the first fit (clear of the code)."""
    unit_px = banner_unit_px(corners)
    return refine_polygon_corners(grey, corners, (float(np.clip(0.15 * unit_px, 3.0, 10.0)),
                                                  float(np.clip(0.1 * unit_px, 3.0, 5.0))))


def refine_polygon_corners(grey: np.ndarray, corners: np.ndarray,
                           half_widths_px: tuple[float, ...]) -> np.ndarray | None:
    """(n, 2) corners of a dark polygon on bright ground, its vertices clockwise on screen:
    each side is fitted as a line to sub-pixel edge points and neighbouring lines are
    intersected, once per band half-width (the rough corners only need to lie within the
    first). None when a side has no clear edge."""
    n = len(corners)
    for half_width_px in half_widths_px:
        lines = [side_line(grey, corners[i], corners[(i + 1) % n], half_width_px)
                 for i in range(n)]
        if any(line is None for line in lines):
            return None
        corners = np.array([intersect_lines(lines[i - 1], lines[i]) for i in range(n)])
        if not np.isfinite(corners).all():
            return None
    return corners


def side_line(grey: np.ndarray, start: np.ndarray, end: np.ndarray, half_width_px: float
              ) -> tuple[np.ndarray, np.ndarray] | None:
    """(point, unit direction) of the edge from `start` to `end` (clockwise on screen, the
    banner on its right), fitted to sub-pixel edge points; None if too few were found."""
    length = np.linalg.norm(end - start)
    direction = (end - start) / length
    outward = np.array([direction[1], -direction[0]])  # off the banner, towards the paper
    n_profiles = int(np.clip(length / 2, 8, 60))
    bases = start + np.linspace(*SIDE_SPAN, n_profiles)[:, None] * (end - start)
    offsets = np.arange(-half_width_px, half_width_px + 1e-9, PROFILE_STEP_PX)
    points = bases[:, None, :] + offsets[None, :, None] * outward
    profiles = map_coordinates(grey, [points[..., 1], points[..., 0]], order=1, mode="nearest")
    edge_offsets = edge_crossings(profiles, offsets)
    found = np.isfinite(edge_offsets)
    if found.sum() < 6:
        return None
    return fit_line(bases[found] + edge_offsets[found, None] * outward)


def edge_crossings(profiles: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(n,) sub-pixel offsets where dark-to-bright profiles (n, m) cross the level halfway
    between their ends (the edge of a symmetric blur): per profile the crossing nearest 0;
    NaN where there is no edge."""
    n_end = max(1, round(END_WINDOW_PX / PROFILE_STEP_PX))
    dark, bright = profiles[:, :n_end].mean(axis=1), profiles[:, -n_end:].mean(axis=1)
    level = (dark + bright) / 2
    above = profiles > level[:, None]
    crossing = ~above[:, :-1] & above[:, 1:]
    k = np.argmin(np.where(crossing, np.abs(offsets[:-1]), np.inf), axis=1)
    rows = np.arange(len(profiles))
    before, after = profiles[rows, k], profiles[rows, k + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        fraction = (level - before) / (after - before)
    found = crossing.any(axis=1) & (bright - dark >= 10.0)  # else occluded, or glare
    return np.where(found, offsets[k] + fraction * (offsets[k + 1] - offsets[k]), np.nan)


def fit_line(points: np.ndarray, max_residual_px: float = 0.5
             ) -> tuple[np.ndarray, np.ndarray] | None:
    """Total-least-squares line (point, unit direction), refitted without the points farther
    than `max_residual_px` or 3 median deviations (stray edges); None if under 6 remain."""
    centre, direction = _total_least_squares(points)
    normal = np.array([-direction[1], direction[0]])
    residual = np.abs((points - centre) @ normal)
    keep = residual <= max(max_residual_px, 3 * np.median(residual))
    if keep.sum() < 6:
        return None
    return _total_least_squares(points[keep])


def _total_least_squares(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    centre = points.mean(axis=0)
    return centre, np.linalg.svd(points - centre)[2][0]


def intersect_lines(line_a, line_b) -> np.ndarray:
    (point_a, dir_a), (point_b, dir_b) = line_a, line_b
    matrix = np.stack([dir_a, -dir_b], axis=1)
    if abs(np.linalg.det(matrix)) < 1e-6:
        return np.full(2, np.nan)
    s = np.linalg.solve(matrix, point_b - point_a)
    return point_a + s[0] * dir_a


# --- The code -----------------------------------------------------------------------------------


def image_from_units(corners: np.ndarray) -> np.ndarray:
    """(3, 3) homography from marker units (x right, y up) to pixels, via the hull corners."""
    model = BANNER_VERTICES_UNITS[list(HULL_CORNERS)].astype(np.float32)
    image = corners[list(HULL_CORNERS)].astype(np.float32)
    return cv2.getPerspectiveTransform(model, image)


def apex_residual_units(corners: np.ndarray) -> float:
    """How far (marker units) the corners' apex lies from where the hull corners put it."""
    units_from_image = np.linalg.inv(image_from_units(corners))
    apex = cv2.perspectiveTransform(corners[None, :1].astype(np.float64), units_from_image)
    return float(np.linalg.norm(apex[0, 0] - BANNER_VERTICES_UNITS[0]))


def read_code_cells(grey: np.ndarray, corners: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(9,) mean grey of each code cell's middle, and the banner's black and paper's white."""
    homography = image_from_units(corners)
    steps = np.linspace(-PATCH_HALF_UNITS, PATCH_HALF_UNITS, 5)
    patch = np.stack(np.meshgrid(steps, steps), axis=-1).reshape(-1, 2)

    def patch_means(centres_units: np.ndarray) -> np.ndarray:
        units = (centres_units[:, None, :] + patch[None]).reshape(-1, 2)
        pixels = cv2.perspectiveTransform(units[None], homography)[0]
        values = map_coordinates(grey, [pixels[:, 1], pixels[:, 0]], order=1, mode="nearest")
        return values.reshape(len(centres_units), -1).mean(axis=1)

    black = float(np.median(patch_means(BLACK_SAMPLES_UNITS)))
    white = float(np.median(patch_means(WHITE_SAMPLES_UNITS)))
    return patch_means(CODE_CELL_CENTRES_UNITS), black, white
