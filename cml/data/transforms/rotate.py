"""Random rotation on an enlarged canvas, carrying landmarks and the bbox exactly (an albumentations ``DualTransform``).

Coordinates follow OpenCV: pixel ``(i, j)`` has its centre at ``x = j, y = i``.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from albumentations.core.transforms_interface import DualTransform

from cml.data.transforms._checks import _border_value, _first_bbox_px, _positive, _probability


def rotation_matrix(
    angle_deg: float, centre_xy: tuple[float, float], shape: tuple[int, int], expand: bool
) -> tuple[np.ndarray, tuple[int, int]]:
    """The 2x3 matrix rotating an image of ``shape`` (h, w) by ``angle_deg`` about ``centre_xy``.

    Positive angles turn the picture counter-clockwise on screen (OpenCV's ``getRotationMatrix2D`` sign).

    Args:
        angle_deg: rotation angle in degrees.
        centre_xy: rotation centre ``(x, y)`` in pixels.
        shape: input ``(h, w)``.
        expand: enlarge the canvas to the rotated image's bounding box (nothing is cut) and centre the rotated
            picture on it; a different rotation centre then only adds a translation, which the re-centring removes.
            Without ``expand`` the canvas keeps ``shape``.

    Returns:
        ``(matrix (2, 3) float64, out_shape (h', w'))``; a point maps as ``matrix @ (x, y, 1)``.
    """
    h, w = shape
    m = cv2.getRotationMatrix2D((float(centre_xy[0]), float(centre_xy[1])), float(angle_deg), 1.0)
    if not expand:
        return m, (h, w)
    # Pixel extents are [-0.5, w - 0.5] x [-0.5, h - 0.5]; rotate their 4 corners.
    corners = np.array([[-0.5, -0.5, 1], [w - 0.5, -0.5, 1], [w - 0.5, h - 0.5, 1], [-0.5, h - 0.5, 1]])
    rotated = corners @ m.T
    lo, hi = rotated.min(axis=0), rotated.max(axis=0)
    # 1e-9 absorbs round-off so that a 90 degree turn of a 224x224 image stays 224x224.
    w_out, h_out = (int(math.ceil(v - 1e-9)) for v in hi - lo)
    m[:, 2] += np.array([(w_out - 1) / 2.0, (h_out - 1) / 2.0]) - (lo + hi) / 2.0
    return m, (h_out, w_out)


class RandomRotate(DualTransform):
    """Rotate by an angle uniform in ``[-limit_deg, limit_deg]``; image, keypoints and bbox share one 2x3 matrix.

    The rotation is about the centre of the first bbox when ``bboxes`` are passed (pascal_voc), otherwise about the
    image centre ``((w - 1) / 2, (h - 1) / 2)``. With ``expand`` the canvas grows to hold the whole rotated image
    (the output shape may differ from the input) and the centre then does not change the output (see
    :func:`rotation_matrix`); it matters with ``expand=False``, where the canvas keeps its shape.
    Keypoints are transformed in float64 without rounding (their albumentations angle column turns with the image);
    a bbox becomes the enclosing box of its 4 rotated corners.

    Args:
        limit_deg: half-range of the angle in degrees (paper: 180).
        p: probability of applying (paper: 0.9).
        expand: enlarge the canvas so nothing is cut.
        border_value: fill value of the uncovered canvas (a number or one per channel).
        interpolation: OpenCV interpolation flag for the image.
    """

    def __init__(
        self,
        limit_deg: float = 180.0,
        p: float = 0.9,
        expand: bool = True,
        border_value: float | tuple[float, ...] = 0.0,
        interpolation: int = cv2.INTER_LINEAR,
    ) -> None:
        super().__init__(p=_probability(p))
        self.limit_deg = _positive("limit_deg", limit_deg, allow_zero=True)
        self.expand = bool(expand)
        self.border_value = _border_value("border_value", border_value)
        self.interpolation = int(interpolation)

    @property
    def targets_as_params(self) -> list[str]:
        return ["image"]

    def get_params_dependent_on_data(self, params: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
        shape = params["shape"]
        h, w = int(shape[0]), int(shape[1])
        angle = self.py_random.uniform(-self.limit_deg, self.limit_deg)
        box = _first_bbox_px(data.get("bboxes"), shape)
        centre = ((w - 1) / 2.0, (h - 1) / 2.0) if box is None else ((box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0)
        matrix, out_shape = rotation_matrix(angle, centre, (h, w), self.expand)
        return {"angle_deg": angle, "matrix": matrix, "out_shape": out_shape}

    def _warp(self, img: np.ndarray, matrix: np.ndarray, out_shape: tuple[int, int], flags: int) -> np.ndarray:
        return cv2.warpAffine(
            img,
            matrix,
            (out_shape[1], out_shape[0]),
            flags=flags,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=self.border_value,
        )

    def apply(self, img: np.ndarray, matrix: np.ndarray, out_shape: tuple[int, int], **params: Any) -> np.ndarray:
        return self._warp(img, matrix, out_shape, self.interpolation)

    def apply_to_mask(
        self, mask: np.ndarray, matrix: np.ndarray, out_shape: tuple[int, int], **params: Any
    ) -> np.ndarray:
        return cv2.warpAffine(mask, matrix, (out_shape[1], out_shape[0]), flags=cv2.INTER_NEAREST)

    def apply_to_keypoints(self, keypoints: np.ndarray, matrix: np.ndarray, **params: Any) -> np.ndarray:
        out = np.array(keypoints, copy=True)
        if out.size == 0:
            return out
        xy = keypoints[:, :2].astype(np.float64)
        out[:, :2] = xy @ matrix[:, :2].T + matrix[:, 2]
        if out.shape[1] > 3:  # albumentations column 3 is the keypoint angle in radians, in [0, 2 pi)
            turn = math.atan2(matrix[1, 0], matrix[0, 0])
            out[:, 3] = np.mod(keypoints[:, 3] + turn, 2 * math.pi)
        return out

    def apply_to_bboxes(
        self, bboxes: np.ndarray, matrix: np.ndarray, out_shape: tuple[int, int], shape: tuple[int, ...], **params: Any
    ) -> np.ndarray:
        out = np.array(bboxes, copy=True)
        if out.size == 0:
            return out
        h, w = shape[:2]
        box = bboxes[:, :4].astype(np.float64) * np.array([w, h, w, h])
        corners = np.stack([box[:, [0, 1]], box[:, [2, 1]], box[:, [2, 3]], box[:, [0, 3]]], axis=1)  # (N, 4, 2)
        rotated = corners @ matrix[:, :2].T + matrix[:, 2]
        h2, w2 = out_shape
        lo, hi = rotated.min(axis=1), rotated.max(axis=1)
        out[:, :4] = np.concatenate([lo, hi], axis=1) / np.array([w2, h2, w2, h2])
        return out

    def get_transform_init_args_names(self) -> tuple[str, ...]:
        return ("limit_deg", "expand", "border_value", "interpolation")
