"""The one preprocessing contract between training, evaluation, the ONNX export and the robot (numpy only).

A garment region goes to the network as training saw it: the bbox is enlarged about its centre by
``bbox_enlarge``, mapped onto an ``input_size`` square by one affine warp (bilinear, pixels outside the image
black), normalised by the ImageNet mean/std on [0, 1]; the heatmaps are decoded by :class:`HeatmapCodec` with the
training sigma and map type, and mapped back through the inverse of the same affine. :class:`Preprocess` holds
those numbers; :meth:`Preprocess.to_metadata` writes them into an exported model and
:meth:`Preprocess.from_metadata` reads them back, so the robot runner cannot crop differently from training.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

import cv2
import numpy as np

from cml.data.codec import HeatmapCodec
from cml.data.tables import FLIP_INDICES, IMAGE_MEAN, IMAGE_STD

#: The training default of the heatmap Gaussian's sigma (heatmap px; every ``configs/data/*.yaml``).
DEFAULT_HEATMAP_SIGMA: Final[float] = 3.0
#: The training default of the bbox enlargement (every ``configs/data/*.yaml``).
DEFAULT_BBOX_ENLARGE: Final[float] = 1.1
#: Crop interpolation and border, fixed: bilinear, pixels outside the image black.
CROP_INTERPOLATION: Final[str] = "bilinear"
CROP_BORDER: Final[str] = "constant 0"


def crop_affine(bbox: np.ndarray, out_size: tuple[int, int], enlarge: float = 1.0) -> np.ndarray:
    """(2, 3) float64 affine taking source pixels to the crop of the enlarged ``bbox`` at ``out_size`` ``(w, h)``.

    ``bbox`` is ``(x1, y1, x2, y2)`` in edge coordinates; the enlarged box ``[cx ± bw/2] x [cy ± bh/2]`` maps onto
    ``[0, w] x [0, h]`` with the pixel-centre convention (``x_out + 0.5 = (x_src + 0.5 - left) * w / bw``).
    """
    x1, y1, x2, y2 = (float(v) for v in np.asarray(bbox).reshape(-1)[:4])
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    bw, bh = (x2 - x1) * enlarge, (y2 - y1) * enlarge
    w, h = out_size
    sx, sy = w / bw, h / bh
    return np.array([[sx, 0, -(cx - bw / 2) * sx - 0.5 + 0.5 * sx], [0, sy, -(cy - bh / 2) * sy - 0.5 + 0.5 * sy]])


def crop_bbox(
    image: np.ndarray, bbox: np.ndarray, out_size: tuple[int, int], enlarge: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """``image (H, W, C)`` -> ``(crop (h, w, C) same dtype, affine (2, 3) source -> crop)``; see :func:`crop_affine`."""
    affine = crop_affine(bbox, out_size, enlarge)
    crop = cv2.warpAffine(
        image, affine, tuple(out_size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )
    return crop, affine


def apply_affine(affine: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points (..., 2)`` through a (2, 3) affine, float64."""
    pts = np.asarray(points, np.float64)
    return pts @ affine[:, :2].T + affine[:, 2]


def invert_affine(affine: np.ndarray) -> np.ndarray:
    """The (2, 3) inverse of a (2, 3) affine."""
    return cv2.invertAffineTransform(np.asarray(affine, np.float64))


@dataclass(frozen=True)
class Preprocess:
    """What a model needs done to a garment region, and how to read its heatmaps.

    Attributes:
        input_size: square network input side (px).
        bbox_enlarge: bbox scale about its centre before cropping.
        heatmap_sigma: training Gaussian sigma (heatmap px); the decoder's covariance window is 3 sigma.
        heatmap_output: ``"spatial_softmax"`` or ``"gaussian"`` (see :class:`HeatmapCodec`).
        heatmap_size: heatmap side (px), the input side unless the model says otherwise.
        mean, std: per-channel RGB normalisation on [0, 1].
        flip_test: run the network on the crop and on its mirror image and average the two (:func:`merge_flip`);
            twice the inference time, a lower error on held-out data (docs/model_card.md).
    """

    input_size: int
    bbox_enlarge: float = DEFAULT_BBOX_ENLARGE
    heatmap_sigma: float = DEFAULT_HEATMAP_SIGMA
    heatmap_output: str = "spatial_softmax"
    heatmap_size: int | None = None
    mean: tuple[float, float, float] = IMAGE_MEAN
    std: tuple[float, float, float] = IMAGE_STD
    flip_test: bool = False

    def __post_init__(self) -> None:
        if self.heatmap_size is None:  # one spelling of "the input resolution", so contracts compare equal
            object.__setattr__(self, "heatmap_size", int(self.input_size))
        if int(self.input_size) <= 0:
            raise ValueError(f"Preprocess: input_size must be positive, got {self.input_size}")
        if not self.bbox_enlarge > 0:
            raise ValueError(f"Preprocess: bbox_enlarge must be > 0, got {self.bbox_enlarge}")
        if not self.heatmap_sigma > 0:
            raise ValueError(f"Preprocess: heatmap_sigma must be > 0, got {self.heatmap_sigma}")
        if self.heatmap_output not in ("gaussian", "spatial_softmax"):
            raise ValueError(
                f"Preprocess: heatmap_output must be 'gaussian' or 'spatial_softmax', got {self.heatmap_output!r}"
            )
        if len(self.mean) != 3 or len(self.std) != 3 or not all(s > 0 for s in self.std):
            raise ValueError(f"Preprocess: mean and std must be 3 values (std > 0), got {self.mean}, {self.std}")

    @property
    def size(self) -> tuple[int, int]:
        return (int(self.input_size), int(self.input_size))

    def codec(self) -> HeatmapCodec:
        """The heatmap codec of this contract."""
        hm = int(self.heatmap_size or self.input_size)
        return HeatmapCodec(self.size, (hm, hm), self.heatmap_sigma, heatmap_output=self.heatmap_output)

    def crop(self, image: np.ndarray, bbox: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``image (H, W, 3) uint8`` and its garment ``bbox`` -> ``(crop (S, S, 3) uint8, affine source -> crop)``."""
        return crop_bbox(image, bbox, self.size, self.bbox_enlarge)

    def normalise(self, crop: np.ndarray) -> np.ndarray:
        """``crop (S, S, 3) uint8`` RGB -> ``(3, S, S) float32`` network input."""
        mean = np.asarray(self.mean, np.float32) * 255
        std = np.asarray(self.std, np.float32) * 255
        return np.ascontiguousarray(((crop.astype(np.float32) - mean) / std).transpose(2, 0, 1))

    # -- the exported form ---------------------------------------------------------------------------------------
    def to_metadata(self) -> dict[str, str]:
        """``cml.*`` metadata strings for an exported model."""
        return {
            "cml.input_size": str(int(self.input_size)),
            "cml.bbox_enlarge": repr(float(self.bbox_enlarge)),
            "cml.crop": f"{CROP_INTERPOLATION}, border {CROP_BORDER}",
            "cml.mean": json.dumps(list(self.mean)),
            "cml.std": json.dumps(list(self.std)),
            "cml.heatmap_sigma": repr(float(self.heatmap_sigma)),
            "cml.heatmap_output": self.heatmap_output,
            "cml.heatmap_size": str(int(self.heatmap_size or self.input_size)),
            "cml.flip_test": "true" if self.flip_test else "false",
        }

    @classmethod
    def from_metadata(cls, meta: Mapping[str, str], where: str = "metadata") -> Preprocess:
        """Read :meth:`to_metadata`'s keys back. Models exported before the contract carried the crop and
        heatmap keys get the training defaults (enlarge 1.1, sigma 3.0, Gaussian maps), which is what they were
        trained with.

        Raises:
            ValueError: naming ``where`` and the key, for a missing input size or a malformed value.
        """

        def number(key: str, default: float | None) -> float:
            raw = meta.get(key)
            if raw is None:
                if default is None:
                    raise ValueError(f"{where}: metadata lacks {key}")
                return default
            try:
                return float(json.loads(raw))
            except (ValueError, TypeError) as err:
                raise ValueError(f"{where}: metadata {key}={raw!r} is not a number") from err

        def triple(key: str, default: tuple[float, float, float]) -> tuple[float, float, float]:
            raw = meta.get(key)
            if raw is None:
                return default
            try:
                values = [float(v) for v in json.loads(raw)]
            except (ValueError, TypeError) as err:
                raise ValueError(f"{where}: metadata {key}={raw!r} is not a JSON list of 3 numbers") from err
            if len(values) != 3:
                raise ValueError(f"{where}: metadata {key}={raw!r} must hold 3 numbers")
            return (values[0], values[1], values[2])

        output = meta.get("cml.heatmap_output", "gaussian")
        flip = meta.get("cml.flip_test", "false")
        if flip not in ("true", "false"):
            raise ValueError(f"{where}: metadata cml.flip_test={flip!r} must be 'true' or 'false'")
        try:
            return cls(
                input_size=int(number("cml.input_size", None)),
                bbox_enlarge=number("cml.bbox_enlarge", DEFAULT_BBOX_ENLARGE),
                heatmap_sigma=number("cml.heatmap_sigma", DEFAULT_HEATMAP_SIGMA),
                heatmap_output=output,
                heatmap_size=int(number("cml.heatmap_size", number("cml.input_size", None))),
                mean=triple("cml.mean", IMAGE_MEAN),
                std=triple("cml.std", IMAGE_STD),
                flip_test=flip == "true",
            )
        except ValueError as err:
            if str(err).startswith(where):
                raise
            raise ValueError(f"{where}: {err}") from err


def flip_batch(images: np.ndarray) -> np.ndarray:
    """Network inputs ``(..., 3, S, S)`` mirrored left to right (the flip test's second pass)."""
    return np.ascontiguousarray(images[..., ::-1])


def merge_flip(
    outputs: Mapping[str, np.ndarray], flipped: Mapping[str, np.ndarray], heatmap_output: str
) -> dict[str, np.ndarray]:
    """Average a batch's outputs with those of its mirror image (:func:`flip_batch`).

    The mirrored heatmaps are flipped back and their left/right channels swapped (``FLIP_INDICES``); spatial-softmax
    maps are averaged as distributions (the result is the log of the mean of the two softmaxes, still logits),
    Gaussian maps as they are; category and attribute logits are averaged (a garment's category does not change
    in a mirror). Shapes ``(B, K, h, w)`` and ``(B, C)`` as :meth:`OnnxLandmarkDetector.run` returns them.
    """
    a = np.asarray(outputs["heatmaps"], np.float32)
    b = np.asarray(flipped["heatmaps"], np.float32)[:, list(FLIP_INDICES), :, ::-1]
    if heatmap_output == "spatial_softmax":
        n, k, h, w = a.shape

        def softmax(x: np.ndarray) -> np.ndarray:
            x = x.reshape(n, k, -1)
            e = np.exp(x - x.max(axis=-1, keepdims=True))
            return e / e.sum(axis=-1, keepdims=True)

        heatmaps = np.log(np.maximum(0.5 * (softmax(a) + softmax(b)), 1e-30)).reshape(n, k, h, w)
    else:
        heatmaps = 0.5 * (a + b)
    merged = {"heatmaps": np.ascontiguousarray(heatmaps, dtype=np.float32)}
    for key in outputs:
        if key != "heatmaps":
            merged[key] = (0.5 * (np.asarray(outputs[key]) + np.asarray(flipped[key]))).astype(np.float32)
    return merged
