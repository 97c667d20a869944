"""Dense optical flow between consecutive frames and the clothing region it moves in.

- :class:`FlowComputer`: Farneback (the paper's) or DIS (OpenCV's dense inverse search: the ultrafast preset from
  320 pixels wide, the medium preset below; faster on a CPU), both from OpenCV.
- :class:`SkinModel`: the skin colour, learned from the pixels the 3-D leg model covers before dressing starts.
- :func:`segment_clothing`: the clothing region. The paper cuts a graph seeded automatically from the 3-D leg
  positions, colour unlike skin and large flow; here OpenCV's GrabCut does the graph cut, on a reduced image, with
  those seeds: definite clothing = large flow and colour unlike skin, definite background = skin-coloured pixels on
  the legs, probable clothing = colour unlike skin next to the moving clothing, probable background = the rest.
"""

from __future__ import annotations

import cv2
import numpy as np

from cml.classic.trousers.config import FlowConfig, FlowMethod


class UnknownState(ValueError):
    """The frame pair cannot be judged (no clothing region, no flow, no legs); the reason says which."""


class FlowComputer:
    """Dense flow ``(H, W, 2)`` float32 pixels from the previous to the current grey image."""

    def __init__(self, method: FlowMethod = "dis") -> None:
        if method not in ("farneback", "dis"):
            raise ValueError(f"unknown flow method {method!r}; known: farneback, dis")
        self.method = method
        self._dis: dict[bool, cv2.DISOpticalFlow] = {}

    def _dis_for(self, width_px: int) -> cv2.DISOpticalFlow:
        # Ultrafast's 8-pixel patches find little flow in images under 320 pixels wide: use the medium preset there.
        small = width_px < 320
        if small not in self._dis:
            preset = cv2.DISOPTICAL_FLOW_PRESET_MEDIUM if small else cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST
            self._dis[small] = cv2.DISOpticalFlow_create(preset)  # type: ignore[attr-defined]
        return self._dis[small]

    def __call__(self, prev_grey: np.ndarray, grey: np.ndarray) -> np.ndarray:
        """``prev_grey, grey (H, W) uint8`` -> ``flow (H, W, 2) float32``.

        Raises:
            ValueError: for images of different or non-2-D shapes.
        """
        if prev_grey.shape != grey.shape or grey.ndim != 2:
            raise ValueError(f"flow needs two grey images of one shape, got {prev_grey.shape} and {grey.shape}")
        if self.method == "dis":
            return np.asarray(self._dis_for(grey.shape[1]).calc(prev_grey, grey, None))  # type: ignore[call-overload]
        return cv2.calcOpticalFlowFarneback(prev_grey, grey, None, 0.5, 3, 15, 3, 5, 1.2, 0)


def to_grey(rgb: np.ndarray) -> np.ndarray:
    """``rgb (H, W, 3) uint8`` -> ``(H, W) uint8``."""
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


class SkinModel:
    """Skin colour as a Gaussian in the (a*, b*) plane of CIELAB (lightness ignored: shading varies).

    Args:
        rgb: ``(H, W, 3) uint8`` an image in which ``mask`` covers (mostly) skin.
        mask: ``(H, W) bool``, e.g. the projected leg model.
        max_distance: a pixel is skin-like within this Mahalanobis distance.

    Raises:
        UnknownState: when ``mask`` covers fewer than 20 pixels.
    """

    def __init__(self, rgb: np.ndarray, mask: np.ndarray, max_distance: float = 3.0) -> None:
        if int(mask.sum()) < 20:
            raise UnknownState(f"no legs to learn the skin colour from ({int(mask.sum())} leg pixels)")
        ab = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2LAB)[..., 1:].astype(np.float32)[mask]
        self.mean = ab.mean(0)
        cov = np.cov(ab.T) + np.eye(2) * 4.0
        self.inv_cov = np.linalg.inv(cov)
        self.max_distance = max_distance

    def likely(self, rgb: np.ndarray) -> np.ndarray:
        """``(H, W) bool`` skin-coloured pixels of ``rgb``."""
        ab = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2LAB)[..., 1:].astype(np.float32) - self.mean
        d2 = np.einsum("...i,ij,...j->...", ab, self.inv_cov, ab)
        return d2 < self.max_distance**2


def segment_clothing(rgb: np.ndarray, flow: np.ndarray, leg_mask: np.ndarray, skin: SkinModel,
                     config: FlowConfig | None = None) -> np.ndarray:
    """The clothing region of the current frame.

    Args:
        rgb: ``(H, W, 3) uint8`` the current frame.
        flow: ``(H, W, 2)`` flow from the previous frame.
        leg_mask: ``(H, W) bool`` the projected 3-D leg model.
        skin: the skin colour.
        config: the flow settings (``segment``, ``segment_width_px``, ``seed_flow_px``).

    Returns:
        ``(H, W) bool``; empty when nothing moves unlike skin (then there is no clothing to judge).
    """
    cfg = config or FlowConfig()
    h, w = rgb.shape[:2]
    scale = min(1.0, cfg.segment_width_px / w)
    sw, sh = max(8, int(round(w * scale))), max(8, int(round(h * scale)))
    small = cv2.resize(rgb, (sw, sh), interpolation=cv2.INTER_AREA)
    f_small = cv2.resize(flow, (sw, sh), interpolation=cv2.INTER_AREA)
    mag = cv2.magnitude(f_small[..., 0], f_small[..., 1]) * (640.0 / w)
    legs = cv2.resize(leg_mask.astype(np.uint8), (sw, sh), interpolation=cv2.INTER_NEAREST).astype(bool)
    skin_px = skin.likely(small)
    fg = (mag > cfg.seed_flow_px) & ~skin_px
    if int(fg.sum()) < 4:
        return np.zeros((h, w), bool)
    near = cv2.dilate(fg.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    if cfg.segment == "seeds":
        out_small = near & ~skin_px
    else:
        gc = np.full((sh, sw), cv2.GC_PR_BGD, np.uint8)
        gc[near & ~skin_px] = cv2.GC_PR_FGD
        gc[fg] = cv2.GC_FGD
        gc[legs & skin_px] = cv2.GC_BGD
        if not np.any(gc == cv2.GC_BGD):
            gc[0, :] = cv2.GC_BGD  # GrabCut needs background samples: the top row shows the seat and body
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        cv2.setRNGSeed(0)  # GrabCut's k-means start draws from OpenCV's generator: the same frame, the same cut
        cv2.grabCut(small, gc, None, bgd, fgd, cfg.grabcut_iterations,  # type: ignore[call-overload]
                    cv2.GC_INIT_WITH_MASK)
        out_small = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
    return cv2.resize(out_small.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)


def draw_flow(rgb: np.ndarray, flow: np.ndarray, mask: np.ndarray | None = None, step_px: int = 8,
              scale: float = 2.0) -> np.ndarray:
    """``rgb (H, W, 3) uint8`` with the flow field drawn as arrows every ``step_px`` (inside ``mask`` when given)
    and the mask's outline."""
    out = np.ascontiguousarray(rgb).copy()
    h, w = out.shape[:2]
    if mask is not None and mask.any():
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, (255, 255, 0), 1)
    for y in range(step_px // 2, h, step_px):
        for x in range(step_px // 2, w, step_px):
            if mask is not None and not mask[y, x]:
                continue
            fx, fy = flow[y, x]
            if fx * fx + fy * fy < 0.25:
                continue
            cv2.arrowedLine(out, (x, y), (int(round(x + scale * fx)), int(round(y + scale * fy))), (255, 255, 255),
                            1, tipLength=0.3)
    return out
