"""What a fold detector returns, and its debug figure."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass
class CandidatePath:
    """One candidate unfold direction.

    Attributes:
        start: (2,) float32 ``(x, y)`` pixels, where the path starts (the flap centroid for the paper method).
        end: (2,) float32 ``(x, y)`` pixels, the midpoint of the polygon edge it aims at.
        edge: index of that polygon edge (edge ``i`` joins vertices ``i`` and ``i + 1``, wrapping).
        score: the paper's bumpiness ``B = sum |path(i) - path(i-1)|`` (lower is better, grey levels) or the
            improved variant's crease score (higher is better).
    """

    start: np.ndarray
    end: np.ndarray
    edge: int
    score: float


@dataclass
class FoldDetection:
    """Output of a fold detector on one frame (all coordinates are depth-image pixels ``(x, y)``).

    Attributes:
        method: ``"paper"``, ``"improved"`` or an oracle name.
        garment: (H, W) bool garment mask.
        polygon: (N, 2) float32 closed RDP polygon of the garment.
        regions: (H, W) int32 segmentation labels (0 outside the garment; 1..R regions).
        region_heights: (R,) float32 mean height of each region (index ``r - 1``; grey levels or metres).
        flap: (H, W) bool, the region taken to be the fold lying on top.
        paths: every candidate, in polygon-edge order.
        chosen: index into ``paths`` of the chosen direction.
        direction: (2,) float32 unit vector, the unfold direction (from pick towards place).
        pick: (2,) float32 pick point.
        place: (2,) float32 place point (clipped to the table when it fell off; see ``place_clipped``).
        fold_line: (2, 2) float32 two points of the estimated fold (crease) line.
        table: (H, W) bool table surface (valid near-plane pixels plus the garment).
        place_clipped: True when the raw place point left the table and was pulled back along the move.
        timings_ms: wall time of each stage in milliseconds (``"total"`` included).
    """

    method: str
    garment: np.ndarray
    polygon: np.ndarray
    regions: np.ndarray
    region_heights: np.ndarray
    flap: np.ndarray
    paths: list[CandidatePath]
    chosen: int
    direction: np.ndarray
    pick: np.ndarray
    place: np.ndarray
    fold_line: np.ndarray
    table: np.ndarray
    place_clipped: bool = False
    timings_ms: dict[str, float] = field(default_factory=dict)

    def figure(self, depth_m: np.ndarray | None = None, title: str = "") -> np.ndarray:
        """The debug figure of :func:`draw_detection`: (H, W, 3) uint8 RGB."""
        return draw_detection(self, depth_m, title or self.method)


def _pt(p: np.ndarray) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def draw_detection(det: FoldDetection, depth_m: np.ndarray | None = None, title: str = "") -> np.ndarray:
    """Debug figure: height-coloured garment with regions, flap, polygon, candidate paths, pick and place.

    Args:
        det: a detection.
        depth_m: optional (H, W) float metres (0 invalid) used as the background; otherwise the regions.
        title: text written in the top-left corner.

    Returns:
        (H, W, 3) uint8 RGB.
    """
    h, w = det.garment.shape
    if depth_m is not None and np.any(depth_m > 0):
        valid = depth_m > 0
        lo, hi = np.percentile(depth_m[valid], [1, 99])
        gray = np.clip((hi - depth_m) / max(hi - lo, 1e-6) * 255.0, 0, 255).astype(np.uint8)
        gray[~valid] = 0
        canvas = cv2.cvtColor(cv2.applyColorMap(gray, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)
    else:
        canvas = np.full((h, w, 3), 40, np.uint8)
    n_regions = int(det.regions.max())
    if n_regions > 0:
        rng = np.random.default_rng(0)
        colours = rng.integers(60, 255, size=(n_regions + 1, 3)).astype(np.uint8)
        edges = cv2.morphologyEx(det.regions.astype(np.float32), cv2.MORPH_GRADIENT, np.ones((3, 3))) > 0
        edges &= det.garment
        canvas[edges] = colours[det.regions[edges]]
    flap_edge = cv2.morphologyEx(det.flap.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    canvas[flap_edge] = (255, 60, 60)
    cv2.polylines(canvas, [np.round(det.polygon).astype(np.int32)], True, (255, 255, 255), 1, cv2.LINE_AA)
    for i, path in enumerate(det.paths):
        colour = (255, 220, 0) if i == det.chosen else (150, 150, 150)
        cv2.line(canvas, _pt(path.start), _pt(path.end), colour, 2 if i == det.chosen else 1, cv2.LINE_AA)
    a, b = det.fold_line
    d = b - a
    if np.linalg.norm(d) > 0:
        d = d / np.linalg.norm(d) * max(h, w)
        cv2.line(canvas, _pt(a - d), _pt(a + d), (255, 0, 255), 1, cv2.LINE_AA)
    cv2.arrowedLine(canvas, _pt(det.pick), _pt(det.place), (0, 255, 255), 2, cv2.LINE_AA, tipLength=0.08)
    cv2.circle(canvas, _pt(det.place), 6, (0, 0, 255), -1, cv2.LINE_AA)
    cv2.circle(canvas, _pt(det.pick), 6, (255, 0, 0), -1, cv2.LINE_AA)  # on top: visible when the place is near
    if title:
        cv2.putText(canvas, title, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(canvas, title, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return canvas
