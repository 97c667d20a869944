"""Every parameter of the fold detectors, with its meaning and unit.

Two presets share one dataclass: :func:`paper_config` reproduces the method of "Towards Robotic Garment Folding:
A Vision Approach for Fold Detection" (HSV/table-plane background, RDP polygon, watershed on a grayscale height
map, bumpiness of candidate paths); :func:`improved_config` is the variant of :mod:`cml.classic.folds.improved`
(table-plane heights, mask-aware smoothing, two-layer threshold, crease test along the contour).

Depth input convention (both detectors): ``uint16`` is millimetres, any floating dtype is metres; ``0`` (or NaN
for floats) marks an invalid pixel. Any other dtype is rejected with a ``TypeError``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Literal

Background = Literal["auto", "hsv", "depth"]
HeightSource = Literal["raw", "plane"]
MarkerRule = Literal["low_gradient", "bands"]


@dataclass(frozen=True)
class FoldConfig:
    """Parameters of fold detection. Pixel sizes refer to the depth image (640x480 in the references).

    Attributes:
        background: garment/table separation: ``"hsv"`` thresholds saturation and value of the RGB view (white
            table, needs an RGB image registered to the depth); ``"depth"`` keeps pixels above the fitted table
            plane; ``"auto"`` uses ``"hsv"`` when an RGB image is given, else ``"depth"``.
        hsv_min_saturation: HSV path, a pixel is cloth when its saturation (0..255) is at least this ...
        hsv_max_value: ... or its value (0..255) is at most this (dark cloth on a white table).
        depth_min_height_m: depth path, cloth is at least this high above the table plane (metres), measured on
            the height map smoothed by ``smooth_px``.
        depth_hysteresis_frac: depth path, cloth connected to such pixels may be as low as this fraction of
            ``depth_min_height_m`` (hysteresis: thin single layers next to thicker ones).
        plane_subsample_px: the table plane is fitted on every n-th pixel in both directions (pixels).
        plane_iterations: robust re-fits of the table plane (each drops points far from the last fit).
        plane_inlier_m: final inlier band of the table plane fit (metres; the band starts at 10x this).
        table_band_m: a valid pixel within this height of the plane counts as table (metres; for the "pick and
            place on the table" check and the clipping of the place point).
        open_px: morphological opening of the garment mask (pixels, kernel size; removes speckle).
        close_px: morphological closing of the garment mask (pixels, kernel size; bridges small gaps).
        min_garment_frac: the garment must cover at least this fraction of the image, else detection falls back
            to the highest part of the scene (so the detector always answers).
        rdp_epsilon_frac: Ramer-Douglas-Peucker tolerance as a fraction of the contour perimeter.
        min_edge_px: polygon edges shorter than this are not fold-axis candidates (pixels). Not in the paper,
            whose every polygon edge is a candidate: 0 (the default) keeps them all; 12 was this package's earlier
            default, which dropped the short edges RDP leaves at corners.
        height_source: ``"raw"``: the grayscale height map is the inverted depth normalised inside the garment
            (the paper; a tilted table shows as a height ramp); ``"plane"``: height above the fitted table plane.
        gray_percentiles: the raw grayscale map maps these depth percentiles inside the garment to 255 and 0.
        median_px: median filter on the grayscale map before watershed and path sampling (pixels, odd).
        watershed_markers: how the paper's watershed is seeded: ``"low_gradient"``, the connected areas where the
            grey map's gradient is at most ``marker_max_gradient``, or ``"bands"``, the flat areas of
            ``watershed_levels`` grey-level bands (this package's earlier rule).
        marker_max_gradient: low-gradient markers: largest gradient magnitude of the grey map (grey levels per
            pixel, after a 1 px Gaussian) inside a marker.
        watershed_levels: band markers: number of grey-level bands.
        marker_erode_px: erosion of each marker area before it becomes a marker (pixels; keeps markers off steps).
        min_marker_px: connected marker areas smaller than this are not markers (pixels).
        min_region_frac: regions smaller than this fraction of the garment are noise and cannot be the fold.
        path_step_px: sampling step of the candidate paths (pixels).
        smooth_px: box size of the mask-aware height smoothing of the improved variant (pixels, odd).
        layer_min_step_m: improved variant: the two-layer threshold is accepted only when the two class means
            differ by at least this (metres); otherwise the highest ``layer_fallback_frac`` of the garment is used.
        layer_fallback_frac: see ``layer_min_step_m``.
        crease_inset_px: the crease test samples the flap this far inside the candidate edge (pixels).
        crease_touch_px: the flap touches a candidate edge when it begins within this distance inside the
            sampling line (pixels; the smoothing rounds the flap's border off by about ``smooth_px / 2``).
        crease_march_px: the crease test marches at most this far perpendicular to the edge (pixels).
        crease_fit_band_px: contour points within this distance of the chosen edge refine the fold line (pixels).
        pick_margin_px: the pick point is at least this far inside the flap's free edge (pixels) ...
        pick_depth_frac: ... and at most this fraction of the way from the crease to the free edge (improved).
        focal_px: improved variant: focal length of the depth camera (pixels, principal point at the image
            centre; 525 for Kinect/Xtion-class sensors at 640x480). The place point is the pick mirrored across
            the crease *on the table plane*, which stays exact in oblique views. ``None`` mirrors in the image.
    """

    background: Background = "auto"
    hsv_min_saturation: int = 60
    hsv_max_value: int = 110
    depth_min_height_m: float = 0.004
    depth_hysteresis_frac: float = 0.5
    plane_subsample_px: int = 8
    plane_iterations: int = 6
    plane_inlier_m: float = 0.004
    table_band_m: float = 0.03
    open_px: int = 5
    close_px: int = 7
    min_garment_frac: float = 0.01
    rdp_epsilon_frac: float = 0.01
    min_edge_px: float = 0.0
    height_source: HeightSource = "raw"
    gray_percentiles: tuple[float, float] = (1.0, 99.0)
    median_px: int = 5
    watershed_markers: MarkerRule = "low_gradient"
    marker_max_gradient: float = 8.0
    watershed_levels: int = 8
    marker_erode_px: int = 3
    min_marker_px: int = 30
    min_region_frac: float = 0.02
    path_step_px: float = 2.0
    smooth_px: int = 15
    layer_min_step_m: float = 0.0006
    layer_fallback_frac: float = 0.3
    crease_inset_px: float = 3.0
    crease_touch_px: float = 8.0
    crease_march_px: float = 400.0
    crease_fit_band_px: float = 4.0
    pick_margin_px: float = 8.0
    pick_depth_frac: float = 0.75
    focal_px: float | None = 525.0

    def __post_init__(self) -> None:
        if self.background not in ("auto", "hsv", "depth"):
            raise ValueError(f"FoldConfig.background must be 'auto', 'hsv' or 'depth', got {self.background!r}")
        if self.watershed_markers not in ("low_gradient", "bands"):
            raise ValueError(
                f"FoldConfig.watershed_markers must be 'low_gradient' or 'bands', got {self.watershed_markers!r}"
            )
        if self.height_source not in ("raw", "plane"):
            raise ValueError(f"FoldConfig.height_source must be 'raw' or 'plane', got {self.height_source!r}")
        for name in ("median_px", "smooth_px"):
            value = getattr(self, name)
            if value < 1 or value % 2 == 0:
                raise ValueError(f"FoldConfig.{name} must be a positive odd number of pixels, got {value}")
        if not 0.0 < self.rdp_epsilon_frac < 0.5:
            raise ValueError(f"FoldConfig.rdp_epsilon_frac must lie in (0, 0.5), got {self.rdp_epsilon_frac}")
        if self.path_step_px <= 0 or self.plane_subsample_px < 1 or self.watershed_levels < 2:
            raise ValueError("FoldConfig: path_step_px > 0, plane_subsample_px >= 1 and watershed_levels >= 2 needed")
        lo, hi = self.gray_percentiles
        if not 0.0 <= lo < hi <= 100.0:
            raise ValueError(f"FoldConfig.gray_percentiles needs 0 <= lo < hi <= 100, got {self.gray_percentiles}")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def paper_config(**overrides: object) -> FoldConfig:
    """The paper's method: grayscale map from raw depth, watershed, bumpiness (fields may be overridden)."""
    return replace(FoldConfig(height_source="raw"), **overrides)  # type: ignore[arg-type]


def improved_config(**overrides: object) -> FoldConfig:
    """The improved variant: heights above the fitted table plane (fields may be overridden)."""
    return replace(FoldConfig(height_source="plane"), **overrides)  # type: ignore[arg-type]
