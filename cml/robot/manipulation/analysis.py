"""The analysis step: the camera image warped to a virtual camera straight above the table, the garment's contour
and bounding box there, perception on that region, and each landmark mapped back onto the table plane with its
uncertainty ``U_i = w_i * lambda_max(cov_i)`` (m²).

The virtual view is a :class:`cml.robot.geometry.TopDownView` with its bottom edge along the table's ``+x`` axis (the
templates' bottom edge), so the homography from the camera is computed once from the calibration. No torch, no
MuJoCo: a perception is anything with a :meth:`Perception.perceive` method (:class:`OnnxPerception` wraps the
exported network, :class:`cml.robot.manipulation.oracle.OraclePerception` reads the simulator's truth).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from cml.data.tables import CATEGORY_NAMES, NUM_LANDMARKS
from cml.robot.geometry import TopDownView, apply_homography, invert_homography
from cml.robot.interface import Observation
from cml.robot.manipulation.config import StretchConfig

#: Category name of a garment without a DeepFashion category (the towel).
NO_CATEGORY_NAME = "none"


@dataclass(frozen=True)
class Percept:
    """What a perception reports for one garment, in the pixel frame of the image it was given.

    Attributes:
        landmarks_px: (8, 2) float64 landmark pixels (every row filled; an unseen landmark has a large covariance).
        covariance_px2: (8, 2, 2) float64 positional covariance, px².
        category: category name (DeepFashion, or ``none``).
        category_prob: the probability of that category.
    """

    landmarks_px: np.ndarray
    covariance_px2: np.ndarray
    category: str
    category_prob: float


class Perception(Protocol):
    """Landmarks and category of the garment in the virtual view."""

    def perceive(
        self, view_rgb: np.ndarray, bbox_px: np.ndarray, observation: Observation, camera_to_view: np.ndarray
    ) -> Percept:
        """``view_rgb (h, w, 3) uint8``, the garment's ``bbox_px (4,)`` x1 y1 x2 y2 there, the camera frame it was
        warped from and the homography ``camera_to_view (3, 3)`` -> a :class:`Percept` in view pixels."""
        ...


class OnnxPerception:
    """The exported landmark + category network through :class:`cml.robot.perception.OnnxLandmarkDetector`.

    With ``rotations_deg`` the network also sees the view turned by each angle about the box's centre (a box of
    the same size there); each estimate is turned back, and a landmark's covariance gains the spread of those
    estimates about the unturned one (the mean outer product of their differences), so a landmark the network
    places differently when the garment merely turns is less certain. The landmarks and the category stay the
    unturned view's.

    Args:
        path: the ``.onnx`` file.
        intra_op_threads: onnxruntime threads (0: its default).
        rotations_deg: the extra views' angles (counter-clockwise in the image); empty: one view.
    """

    def __init__(self, path: str | Path, intra_op_threads: int = 1, rotations_deg: tuple[float, ...] = ()) -> None:
        from cml.robot.perception import OnnxLandmarkDetector

        self.detector = OnnxLandmarkDetector(path, intra_op_threads=intra_op_threads)
        self.rotations_deg = tuple(float(a) for a in rotations_deg)

    def perceive(
        self, view_rgb: np.ndarray, bbox_px: np.ndarray, observation: Observation, camera_to_view: np.ndarray
    ) -> Percept:
        det = self.detector.detect(view_rgb, bbox_px)
        name = det.category_name
        if name not in CATEGORY_NAMES:
            name = NO_CATEGORY_NAME
        landmarks = det.landmarks.astype(np.float64)
        covariance = det.covariance.astype(np.float64)
        if self.rotations_deg:
            turned = [self._turned_estimate(view_rgb, bbox_px, a) for a in self.rotations_deg]
            d = np.stack(turned) - landmarks[None]  # (R, 8, 2)
            covariance = covariance + np.einsum("rki,rkj->kij", d, d) / len(turned)
        return Percept(
            landmarks_px=landmarks,
            covariance_px2=covariance,
            category=name,
            category_prob=float(det.category_probs[det.category]),
        )

    def _turned_estimate(self, view_rgb: np.ndarray, bbox_px: np.ndarray, angle_deg: float) -> np.ndarray:
        """(8, 2) the landmarks the network finds in the view turned by ``angle_deg`` about the box's centre,
        turned back into the view's pixels."""
        box = np.asarray(bbox_px, np.float64)
        centre = (box[:2] + box[2:]) / 2.0 - 0.5  # edge coordinates -> pixel centres (cv2's convention)
        turn = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), angle_deg, 1.0)
        h, w = view_rgb.shape[:2]
        image = cv2.warpAffine(view_rgb, turn, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        found = self.detector.detect(image, box).landmarks.astype(np.float64)
        back = cv2.invertAffineTransform(turn)
        return found @ back[:, :2].T + back[:, 2]


class GivenCategory:
    """A perception whose category is given rather than classified: the wrapped perception's landmarks and
    covariances, with ``category`` at probability 1. This is a robot told which garment it holds (the paper's runs
    without classification, its Tables 6 and 8), and the one way to handle a garment the classifier has no class
    for (the towel, ``none``).

    Args:
        perception: the perception whose landmarks are used.
        category: a DeepFashion category name, or ``none``.

    Raises:
        ValueError: for a name that is neither.
    """

    def __init__(self, perception: Perception, category: str) -> None:
        if category not in (*CATEGORY_NAMES, NO_CATEGORY_NAME):
            raise ValueError(f"unknown category {category!r}: expected a DeepFashion name or {NO_CATEGORY_NAME!r}")
        self.perception = perception
        self.category = category

    def perceive(
        self, view_rgb: np.ndarray, bbox_px: np.ndarray, observation: Observation, camera_to_view: np.ndarray
    ) -> Percept:
        p = self.perception.perceive(view_rgb, bbox_px, observation, camera_to_view)
        return Percept(landmarks_px=p.landmarks_px, covariance_px2=p.covariance_px2, category=self.category,
                       category_prob=1.0)  # fmt: skip


@dataclass(frozen=True)
class Analysis:
    """One analysis step.

    Attributes:
        view: the virtual top-down camera.
        camera_to_view: (3, 3) homography from the camera's pixels to the view's.
        view_rgb: (h, w, 3) uint8 the warped image.
        mask: (h, w) bool the garment segmentation in the view.
        contour_px: (N, 2) float64 the garment's outer contour in view pixels (empty when lost).
        bbox_px: (4,) float64 x1 y1 x2 y2 edge coordinates of the contour's bounding box in view pixels.
        area_m2: the garment's area on the table.
        centre_xy_m: (2,) centroid of the garment region on the table.
        landmarks_px: (8, 2) landmarks in view pixels.
        landmarks_xy_m: (8, 2) landmarks on the table plane.
        uncertainty_m2: (8,) ``U_i``.
        certain: (8,) bool ``U_i < landmark_limit_m2`` (and finite).
        category: the perceived category.
        category_prob: its probability.
        category_certain: ``category_prob >= class_limit``.
    """

    view: TopDownView
    camera_to_view: np.ndarray
    view_rgb: np.ndarray
    mask: np.ndarray
    contour_px: np.ndarray
    bbox_px: np.ndarray
    area_m2: float
    centre_xy_m: np.ndarray
    landmarks_px: np.ndarray
    landmarks_xy_m: np.ndarray
    uncertainty_m2: np.ndarray
    certain: np.ndarray
    category: str
    category_prob: float
    category_certain: bool

    @property
    def lost(self) -> bool:
        return len(self.contour_px) == 0

    def contour_xy_m(self) -> np.ndarray:
        """(N, 2) the contour on the table plane."""
        return self.view.to_table_m(self.contour_px)[:, :2] if len(self.contour_px) else np.zeros((0, 2))


def make_view(config: StretchConfig) -> TopDownView:
    """The virtual top-down camera of ``config`` (square, centred on the table origin, bottom edge along ``+x``)."""
    s = config.view_size_px
    return TopDownView((0.0, 0.0), s, s, config.view_px_per_m, 0.0, config.plane_z_m)


def landmark_uncertainty(covariance_px2: np.ndarray, weights: np.ndarray, px_per_m: float) -> np.ndarray:
    """``U_i = w_i * lambda_max(cov_i)`` in m²: ``covariance_px2 (K, 2, 2)`` in view pixels², ``weights (K,)``."""
    cov = np.asarray(covariance_px2, np.float64)
    with np.errstate(invalid="ignore"):
        lam = np.linalg.eigvalsh(np.nan_to_num(cov, nan=np.inf, posinf=1e12))[:, -1]
    bad = ~np.all(np.isfinite(cov.reshape(len(cov), -1)), axis=1)
    lam[bad] = np.inf
    return np.asarray(weights, np.float64) * lam / px_per_m**2


def segment_garment(view_rgb: np.ndarray, threshold: float, valid: np.ndarray | None = None) -> np.ndarray:
    """(h, w) bool: pixels whose colour is farther than ``threshold`` (RGB distance) from the table colour, the
    median of the view's border pixels; ``valid`` (h, w) bool excludes pixels the warp did not fill."""
    img = view_rgb.astype(np.float32)
    ring = np.zeros(img.shape[:2], bool)
    ring[:4], ring[-4:], ring[:, :4], ring[:, -4:] = True, True, True, True
    if valid is not None:
        ring &= valid
    table = np.median(img[ring] if ring.any() else img.reshape(-1, 3), axis=0)
    mask = np.linalg.norm(img - table, axis=2) > threshold
    if valid is not None:
        mask &= valid
    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0
    return mask


def garment_contour(mask: np.ndarray) -> np.ndarray:
    """(N, 2) float64 the largest outer contour of ``mask (h, w) bool`` (``cv2.findContours``), empty when none."""
    found, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not found:
        return np.zeros((0, 2))
    best = max(found, key=cv2.contourArea)
    return best.reshape(-1, 2).astype(np.float64)


@dataclass(frozen=True)
class ViewRegion:
    """The garment's region in the virtual view, as the network is given it.

    Attributes:
        view: the virtual top-down camera.
        camera_to_view: (3, 3) homography from the camera's pixels to the view's.
        view_rgb: (h, w, 3) uint8 the warped image.
        mask: (h, w) bool the garment segmentation in the view.
        contour_px: (N, 2) float64 the garment's outer contour in view pixels (empty when lost).
        bbox_px: (4,) float64 x1 y1 x2 y2: the contour's bounding box padded by 10 % of its longer side on every
            side and clipped to the view (zeros when lost): the box handed to perception.
    """

    view: TopDownView
    camera_to_view: np.ndarray
    view_rgb: np.ndarray
    mask: np.ndarray
    contour_px: np.ndarray
    bbox_px: np.ndarray


def garment_region(observation: Observation, config: StretchConfig) -> ViewRegion:
    """Warp the camera frame to the virtual view, segment the garment and box its largest contour (the first half
    of :func:`analyse`; ``cml-synth-views`` writes its training crops with it, so the network trains on the boxes it
    is given)."""
    view = make_view(config)
    h_cv = view.from_camera(observation.intrinsics, observation.extrinsics)
    view_rgb = cv2.warpPerspective(observation.rgb, h_cv, view.size_px, flags=cv2.INTER_LINEAR)
    filled = cv2.warpPerspective(
        np.full(observation.rgb.shape[:2], 255, np.uint8), h_cv, view.size_px, flags=cv2.INTER_NEAREST
    )
    valid = cv2.erode(filled, np.ones((5, 5), np.uint8)) > 0  # the warp's edge blends with black: not garment
    mask = segment_garment(view_rgb, config.segment_threshold, valid)
    contour = garment_contour(mask)
    if len(contour) == 0:
        return ViewRegion(view, h_cv, view_rgb, mask, contour, np.zeros(4))
    x, y, w, h = cv2.boundingRect(contour.astype(np.int32))
    pad = 0.1 * max(w, h)
    bbox = np.array([x - pad, y - pad, x + w + pad, y + h + pad])
    bbox = np.clip(bbox, 0, [view.width_px, view.height_px, view.width_px, view.height_px]).astype(np.float64)
    return ViewRegion(view, h_cv, view_rgb, mask, contour, bbox)


def analyse(observation: Observation, perception: Perception, config: StretchConfig) -> Analysis:
    """The analysis step on one camera frame (see the module docstring)."""
    vr = garment_region(observation, config)
    view, h_cv, view_rgb, mask = vr.view, vr.camera_to_view, vr.view_rgb, vr.mask
    contour, bbox = vr.contour_px, vr.bbox_px
    k2 = config.view_px_per_m**2
    empty = np.full((NUM_LANDMARKS, 2), np.nan)
    if len(contour) == 0:
        inf = np.full(NUM_LANDMARKS, np.inf)
        none = np.zeros(NUM_LANDMARKS, bool)
        return Analysis(view, h_cv, view_rgb, mask, contour, np.zeros(4), 0.0, np.full(2, np.nan), empty, empty, inf,
                        none, NO_CATEGORY_NAME, 0.0, False)  # fmt: skip
    region = np.zeros_like(mask, np.uint8)
    cv2.drawContours(region, [contour.astype(np.int32).reshape(-1, 1, 2)], -1, 1, thickness=-1)
    area_m2 = float(region.sum()) / k2
    ys, xs = np.nonzero(region)
    centre = view.to_table_m(np.array([[xs.mean(), ys.mean()]]))[0, :2]
    percept = perception.perceive(view_rgb, bbox, observation, h_cv)
    lm_px = np.asarray(percept.landmarks_px, np.float64).reshape(NUM_LANDMARKS, 2)
    lm_xy = view.to_table_m(lm_px)[:, :2]
    u = landmark_uncertainty(percept.covariance_px2, np.asarray(config.landmark_weights), config.view_px_per_m)
    certain = np.isfinite(u) & (u < config.landmark_limit_m2) & np.all(np.isfinite(lm_xy), axis=1)
    if config.off_cloth_m > 0:  # a landmark is a point of the cloth: one seen beside it is a perception error
        certain &= distance_to_mask_px(mask, lm_px) <= config.off_cloth_m * config.view_px_per_m
    return Analysis(
        view=view,
        camera_to_view=h_cv,
        view_rgb=view_rgb,
        mask=mask,
        contour_px=contour,
        bbox_px=bbox,
        area_m2=area_m2,
        centre_xy_m=centre,
        landmarks_px=lm_px,
        landmarks_xy_m=lm_xy,
        uncertainty_m2=u,
        certain=certain,
        category=percept.category,
        category_prob=float(percept.category_prob),
        category_certain=bool(percept.category_prob >= config.class_limit),
    )


def distance_to_mask_px(mask: np.ndarray, points_px: np.ndarray) -> np.ndarray:
    """(N,) distance in pixels from each of ``points_px (N, 2)`` to the nearest pixel of ``mask (h, w) bool``
    (0 on it; ``inf`` for a point outside the image or not finite, or an empty mask)."""
    pts = np.asarray(points_px, np.float64).reshape(-1, 2)
    out = np.full(len(pts), np.inf)
    if not mask.any():
        return out
    dist = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 5)
    h, w = mask.shape
    ok = np.all(np.isfinite(pts), axis=1)
    ij = np.round(np.nan_to_num(pts)).astype(np.int64)
    ok &= (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    out[ok] = dist[ij[ok, 1], ij[ok, 0]]
    return out


def view_to_camera(analysis: Analysis, points_px: np.ndarray) -> np.ndarray:
    """(N, 2) camera pixels of view pixels ``points_px (N, 2)``."""
    return apply_homography(invert_homography(analysis.camera_to_view), points_px)
