"""Robot-side landmark + category detection with onnxruntime (no torch import).

The runner reads the preprocessing contract that :func:`cml.train.export.export_onnx` writes into the model's
``metadata_props`` (:class:`cml.data.preprocess.Preprocess`: input size, bbox enlargement, crop, mean/std, heatmap
sigma and map type; landmark order, category names), so a model file is self-describing and the garment region is
cropped exactly as in training. Heatmaps are decoded by :class:`cml.data.codec.HeatmapCodec` (the one decoder of the
project); the largest eigenvalue of each landmark's covariance is the policy's uncertainty.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from cml.data.preprocess import Preprocess, apply_affine, flip_batch, invert_affine, merge_flip

REQUIRED_KEYS: tuple[str, ...] = (
    "cml.input_size",
    "cml.mean",
    "cml.std",
    "cml.landmark_names",
    "cml.category_names",
    "cml.outputs",
)


@dataclass(frozen=True)
class Detection:
    """Landmarks and category of one garment, in the pixel frame of the image passed to ``detect``.

    Attributes:
        landmarks: (K, 2) float32 ``(x, y)`` pixels (pixel-centre convention) in the original image.
        confidence: (K,) float32 decoder confidence (see :class:`cml.data.codec.Decoded`).
        covariance: (K, 2, 2) float32 px² in the original image.
        uncertainty: (K,) float32 largest covariance eigenvalue, px² (the stretching policy's uncertainty).
        category_probs: (C,) float32 softmax of the category logits.
        category: index of the most probable category.
        category_name: its name from the model's metadata.
        landmark_names: the K names, in the order of the rows above.
        attribute_probs: (A,) float32 probability that each attribute is present, or ``None``.
        bbox: (4,) float32 ``(x1, y1, x2, y2)`` edge coordinates of the region that was fed to the network (the
            enlarged bbox; it may reach past the image, where the network saw black).
    """

    landmarks: np.ndarray
    confidence: np.ndarray
    covariance: np.ndarray
    uncertainty: np.ndarray
    category_probs: np.ndarray
    category: int
    category_name: str
    landmark_names: tuple[str, ...]
    attribute_probs: np.ndarray | None
    bbox: np.ndarray


def softmax(logits: np.ndarray, axis: int = -1) -> np.ndarray:
    """Numerically stable softmax along ``axis`` (float32)."""
    z = logits.astype(np.float64) - logits.max(axis=axis, keepdims=True)
    e = np.exp(z)
    return (e / e.sum(axis=axis, keepdims=True)).astype(np.float32)


class OnnxLandmarkDetector:
    """Run an exported landmark + category model with onnxruntime.

    Args:
        path: the ``.onnx`` file (its external ``.data`` file, if any, beside it).
        providers: onnxruntime execution providers (default: CPU).
        intra_op_threads: onnxruntime intra-op threads (0 = onnxruntime's default).
        flip_test: average each detection with that of the mirrored crop; ``None`` (default) = as the model's
            ``cml.flip_test`` metadata says (what its evaluation measured).

    Raises:
        ValueError: naming the file and the problem: missing, empty, not loadable by onnxruntime (random bytes, a
            missing external ``.data`` file), ``cml.*`` contract metadata absent or malformed, or a graph that
            disagrees with it (input shape, output names, landmark or category counts).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        providers: list[str] | None = None,
        intra_op_threads: int = 0,
        flip_test: bool | None = None,
    ) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ValueError(f"{self.path}: ONNX model not found (no such file)")
        if self.path.stat().st_size == 0:
            raise ValueError(f"{self.path}: ONNX model file is empty (0 bytes)")
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        if intra_op_threads:
            options.intra_op_num_threads = int(intra_op_threads)
        try:
            self.session = ort.InferenceSession(
                str(self.path), sess_options=options, providers=providers or ["CPUExecutionProvider"]
            )
        except Exception as e:  # onnxruntime raises its own exception types (InvalidProtobuf, InvalidArgument, ...)
            raise ValueError(f"{self.path}: onnxruntime cannot load it as an ONNX model: {e}") from e
        meta = dict(self.session.get_modelmeta().custom_metadata_map)
        missing = [k for k in REQUIRED_KEYS if k not in meta]
        if missing:
            raise ValueError(f"{self.path}: not a cml export, metadata lacks {missing} (re-export with cml-export)")
        self.metadata = meta
        self.input_size = int(self._meta_json("cml.input_size", int))
        if self.input_size <= 0:
            raise ValueError(f"{self.path}: metadata cml.input_size={self.input_size} must be positive")
        self.mean = self._meta_vector("cml.mean")
        self.std = self._meta_vector("cml.std")
        if not np.all(self.std > 0):
            raise ValueError(f"{self.path}: metadata cml.std={self.std.tolist()} must be positive")
        self.landmark_names: tuple[str, ...] = tuple(self._meta_json("cml.landmark_names", list))
        self.category_names: tuple[str, ...] = tuple(self._meta_json("cml.category_names", list))
        self.output_names: list[str] = list(self._meta_json("cml.outputs", list))
        self.input_name = self.session.get_inputs()[0].name
        self._check_graph()
        self.model_name = meta.get("cml.model_name", "")
        # The training contract: crop, normalisation, and the sigma that sets the covariance window (3 sigma).
        self.contract = Preprocess.from_metadata(meta, where=str(self.path))
        if flip_test is not None:
            self.contract = dataclasses.replace(self.contract, flip_test=bool(flip_test))
        self.flip_test = self.contract.flip_test
        self.heatmap_sigma = self.contract.heatmap_sigma
        self.codec = self.contract.codec()

    def _meta_json(self, key: str, kind: type) -> Any:
        """The JSON value of metadata ``key``, which must be a ``kind``; ``ValueError`` naming file and key."""
        raw = self.metadata[key]
        try:
            value = json.loads(raw)
        except json.JSONDecodeError as e:
            raise ValueError(f"{self.path}: metadata {key}={raw!r} is not valid JSON") from e
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ValueError(f"{self.path}: metadata {key}={raw!r} must be a JSON {kind.__name__}")
        return value

    def _meta_vector(self, key: str) -> np.ndarray:
        """A per-channel (3,) float32 from metadata ``key`` (``cml.mean``, ``cml.std``)."""
        value = self._meta_json(key, list)
        if len(value) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise ValueError(f"{self.path}: metadata {key}={self.metadata[key]!r} must be 3 numbers (R, G, B)")
        return np.asarray(value, np.float32)

    def _check_graph(self) -> None:
        """The graph agrees with its metadata: one (B, 3, S, S) input, the named outputs exist, fixed sizes match."""
        inputs = self.session.get_inputs()
        s = self.input_size
        if len(inputs) != 1:
            raise ValueError(f"{self.path}: expected one input (the image batch), the graph has {len(inputs)}")
        dims = list(inputs[0].shape)
        fixed = [d if isinstance(d, int) else None for d in dims]
        if len(dims) != 4 or fixed[1:] not in ([3, s, s], [3, None, None], [None, None, None]):
            raise ValueError(
                f"{self.path}: input {inputs[0].name!r} has shape {dims}, metadata cml.input_size={s} wants "
                f"(batch, 3, {s}, {s})"
            )
        graph_outputs = {o.name: list(o.shape) for o in self.session.get_outputs()}
        lacking = [n for n in (*self.output_names, "heatmaps", "category_logits") if n not in graph_outputs]
        if lacking:
            raise ValueError(
                f"{self.path}: outputs {sorted(set(lacking))} named by metadata cml.outputs or needed by detect are "
                f"not in the graph (it has {sorted(graph_outputs)})"
            )
        for name, expected, key in (("heatmaps", len(self.landmark_names), "cml.landmark_names"),
                                    ("category_logits", len(self.category_names), "cml.category_names")):  # fmt: skip
            shape = graph_outputs[name]
            if len(shape) > 1 and isinstance(shape[1], int) and shape[1] != expected:
                raise ValueError(
                    f"{self.path}: output {name!r} has {shape[1]} channels, metadata {key} names {expected}"
                )

    # -- preprocessing ---------------------------------------------------------------------------------------------
    def preprocess(self, image_rgb: np.ndarray, bbox: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``image (H, W, 3) uint8`` RGB -> ``(input (3, S, S) float32, affine (2, 3) image -> network input)``.

        Exactly the training crop (:class:`cml.data.preprocess.Preprocess`): the bbox (the whole image when
        ``None``) enlarged about its centre by the model's ``cml.bbox_enlarge``, warped bilinearly onto ``S × S``
        with black outside the image, normalised by the model's mean/std.

        Raises:
            ValueError: for an image that is not a non-empty (H, W, 3) uint8 array, a bbox that is not 4 finite
                numbers, has no area (``x2 <= x1`` or ``y2 <= y1``) or lies wholly outside the image.
        """
        if not isinstance(image_rgb, np.ndarray):
            raise ValueError(f"detect: image must be an (H, W, 3) uint8 RGB array, got {type(image_rgb).__name__}")
        if image_rgb.ndim != 3 or image_rgb.shape[2] != 3 or image_rgb.dtype != np.uint8:
            raise ValueError(f"detect: image must be (H, W, 3) uint8 RGB, got {image_rgb.shape} {image_rgb.dtype}")
        h, w = image_rgb.shape[:2]
        if h == 0 or w == 0:
            raise ValueError(f"detect: image is empty ({w}x{h} pixels)")
        if bbox is None:
            b = np.array([0.0, 0.0, float(w), float(h)])
        else:
            try:
                b = np.asarray(bbox, np.float64).reshape(-1)
            except (TypeError, ValueError) as e:
                raise ValueError(f"detect: bbox must be 4 finite numbers (x1, y1, x2, y2), got {bbox!r}") from e
            if b.shape != (4,) or not np.all(np.isfinite(b)):
                raise ValueError(f"detect: bbox must be 4 finite numbers (x1, y1, x2, y2), got {bbox}")
            if b[2] <= b[0] or b[3] <= b[1]:
                raise ValueError(f"detect: bbox {b.tolist()} has no area (needs x2 > x1 and y2 > y1)")
            if b[2] <= 0 or b[3] <= 0 or b[0] >= w or b[1] >= h:
                raise ValueError(f"detect: bbox {b.tolist()} lies outside the {w}x{h} image (empty inside the image)")
        crop, affine = self.contract.crop(image_rgb, b)
        return self.contract.normalise(crop), affine
    # -- inference -------------------------------------------------------------------------------------------------
    def run(self, batch: np.ndarray) -> dict[str, np.ndarray]:
        """Raw outputs for a preprocessed ``batch (B, 3, S, S) float32``: ``{"heatmaps" (B, K, S, S),
        "category_logits" (B, C)[, "attribute_logits" (B, A, 2)]}``."""
        batch = np.asarray(batch)
        s = self.input_size
        if batch.ndim != 4 or batch.shape[1:] != (3, s, s) or len(batch) == 0:
            raise ValueError(f"run: batch must be (B, 3, {s}, {s}) float32 with B >= 1, got {batch.shape}")
        if batch.dtype.kind not in "iuf":
            raise ValueError(f"run: batch must be real numbers (float32), got dtype {batch.dtype}")
        outs = self.session.run(self.output_names, {self.input_name: batch.astype(np.float32, copy=False)})
        return dict(zip(self.output_names, outs, strict=True))

    def detect(self, image_rgb: np.ndarray, bbox: np.ndarray | None = None) -> Detection:
        """Landmarks, their uncertainty and the category of the garment in ``image_rgb (H, W, 3) uint8``.

        Args:
            image_rgb: the whole camera image, or an already cropped garment (``bbox=None``).
            bbox: optional ``(x1, y1, x2, y2)`` garment box in ``image_rgb`` pixels (edge coordinates).

        Returns:
            :class:`Detection` in the pixel frame of ``image_rgb``.
        """
        x, affine = self.preprocess(image_rgb, bbox)
        out = self.run(x[None])
        if self.flip_test:  # the crop and its mirror image, averaged (cml.data.preprocess.merge_flip)
            out = merge_flip(out, self.run(flip_batch(x[None])), self.contract.heatmap_output)
        decoded = self.codec.decode(out["heatmaps"][0])
        back = invert_affine(affine)  # network input -> image pixels (pixel-centre convention both sides)
        landmarks = apply_affine(back, decoded.positions)
        lin = back[:, :2]
        covariance = lin[None] @ decoded.covariance.astype(np.float64) @ lin.T[None]
        s = float(self.input_size)
        # the input's outer pixel edges, back in the image, as edge coordinates (pixel centre + 0.5)
        region = (apply_affine(back, np.array([[-0.5, -0.5], [s - 0.5, s - 0.5]])) + 0.5).reshape(-1)
        uncertainty = np.linalg.eigvalsh(covariance)[:, -1]
        probs = softmax(out["category_logits"][0])
        category = int(np.argmax(probs))
        attribute_probs = None
        if "attribute_logits" in out:
            attribute_probs = softmax(out["attribute_logits"][0], axis=-1)[:, 1]
        return Detection(
            landmarks=landmarks.astype(np.float32),
            confidence=decoded.confidence.astype(np.float32),
            covariance=covariance.astype(np.float32),
            uncertainty=uncertainty.astype(np.float32),
            category_probs=probs,
            category=category,
            category_name=self.category_names[category] if category < len(self.category_names) else str(category),
            landmark_names=self.landmark_names,
            attribute_probs=attribute_probs,
            bbox=region.astype(np.float32),
        )
