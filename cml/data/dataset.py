"""Torch ``Dataset`` over :class:`~cml.data.schema.Annotation` records: crop, resize, augment, encode heatmaps."""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset, default_collate

from cml.data.codec import HeatmapCodec
from cml.data.errors import DataError, OnError, ProblemReport
from cml.data.preprocess import Preprocess, apply_affine, crop_bbox
from cml.data.schema import Annotation, Sample, load_sample
from cml.data.tables import IMAGE_MEAN, IMAGE_STD

Augment = Callable[..., dict[str, Any]]


def crop_and_resize(
    sample: Sample, out_size: tuple[int, int], enlarge: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crop the (enlarged) bbox and resize it to ``out_size``; pixels outside the image are black.

    The one crop of the project (:func:`cml.data.preprocess.crop_bbox`, which the robot runner uses too).

    Args:
        sample: the source sample.
        out_size: ``(w, h)`` of the result.
        enlarge: the bbox is scaled about its centre by this factor before cropping.

    Returns:
        ``(image (h, w, 3) uint8, landmarks (8, 2) float32 in output pixels, affine (2, 3) source -> output)``.
    """
    image, affine = crop_bbox(sample.image, sample.bbox, out_size, enlarge)
    return image, apply_affine(affine, sample.landmarks).astype(np.float32), affine


def item_seed(base_seed: int, epoch: int, index: int) -> int:
    """A 32-bit seed for one item of one epoch, independent of worker count and order (exact resume)."""
    digest = hashlib.blake2b(f"{base_seed}/{epoch}/{index}".encode(), digest_size=4).digest()
    return int.from_bytes(digest, "little")


class LandmarkDataset(Dataset[dict[str, Any] | None]):
    """Garment crops with heatmap targets.

    Each item is the sample's bbox (enlarged by ``bbox_enlarge``) resized to ``input_size``, augmented, with
    landmarks that leave the image marked invisible and not in the picture. The augmentation of item ``i`` in epoch
    ``e`` is seeded by :func:`item_seed` ``(seed, e, i)``, so every DataLoader worker draws its own stream, the same
    seed reproduces the same epoch whatever the number of workers, and a resumed run sees the same augmentations.
    Call :meth:`set_epoch` before each epoch (with non-persistent workers, the default).

    Args:
        annotations: records from any reader.
        input_size: ``(w, h)`` of the network input.
        heatmap_size: ``(w, h)`` of the targets (default: input size).
        sigma: heatmap Gaussian sigma in heatmap pixels.
        bbox_enlarge: bbox scale factor before cropping.
        augment: albumentations-style callable ``augment(image=, keypoints=, bboxes=) -> dict``; with a
            ``set_random_seed(seed)`` method it is reseeded per item.
        seed: base seed of the augmentation streams.
        on_error: ``"raise"``: a bad sample raises :class:`~cml.data.errors.DataError`; ``"skip"``: the item is
            ``None`` and :func:`collate_skip` drops it and records it in the batch's ``"skipped"`` list.
        heatmap_output: the model's map type (``"spatial_softmax"`` or ``"gaussian"``), for :attr:`codec`'s
            decoding; targets are Gaussians of peak 1 either way.
        bbox_jitter: before cropping, move each bbox side by up to this fraction of the bbox's width or height
            (uniform, seeded per item like the augmentation), as a garment detector's boxes would differ from the
            annotated ones; 0 = crop the annotated box.
    """

    def __init__(
        self,
        annotations: Sequence[Annotation],
        *,
        input_size: tuple[int, int],
        heatmap_size: tuple[int, int] | None = None,
        sigma: float = 2.0,
        bbox_enlarge: float = 1.0,
        augment: Augment | None = None,
        seed: int = 0,
        on_error: OnError = "raise",
        heatmap_output: str = "spatial_softmax",
        bbox_jitter: float = 0.0,
    ) -> None:
        if not 0.0 <= bbox_jitter < 0.5:
            raise ValueError(f"bbox_jitter must be in [0, 0.5), got {bbox_jitter}")
        self.bbox_jitter = float(bbox_jitter)
        self.annotations = list(annotations)
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.codec = HeatmapCodec(
            self.input_size, heatmap_size or self.input_size, sigma, heatmap_output=heatmap_output
        )
        self.bbox_enlarge = bbox_enlarge
        self.augment = augment
        self.seed = seed
        self.on_error = on_error
        self.epoch = 0
        self._mean = np.array(IMAGE_MEAN, np.float32) * 255
        self._std = np.array(IMAGE_STD, np.float32) * 255

    @property
    def preprocess(self) -> Preprocess:
        """The contract this dataset feeds a network with (square inputs), for evaluation and export."""
        w, h = self.input_size
        if w != h:
            raise ValueError(f"LandmarkDataset.preprocess: the contract is for square inputs, got {w}x{h}")
        return Preprocess(
            input_size=w,
            bbox_enlarge=float(self.bbox_enlarge),
            heatmap_sigma=self.codec.sigma,
            heatmap_output=self.codec.heatmap_output,
            heatmap_size=self.codec.heatmap_size[0],
            mean=IMAGE_MEAN,
            std=IMAGE_STD,
        )

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.annotations)

    def __getitem__(self, index: int) -> dict[str, Any] | None:
        try:
            return self._load(index)
        except DataError as e:
            if self.on_error == "raise":
                raise
            return {"skipped": f"{e}"}

    def prepare(
        self, index: int, report: ProblemReport | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Sample]:
        """The augmented crop before tensor conversion; the sample's repairs (a bbox clipped at the image edge, ...)
        go to ``report``, so training, evaluation and ``cml-data check`` report the same defects.

        Returns:
            ``(image (h, w, 3) uint8, landmarks (8, 2) float32 px, visible (8,) uint8, in_picture (8,) uint8,
            sample)``.
        """
        sample = load_sample(self.annotations[index], report, with_depth=False)
        w, h = self.input_size
        if self.bbox_jitter > 0:
            sample = replace(sample, bbox=self._jittered_bbox(sample.bbox, index))
        image, lms, _ = crop_and_resize(sample, self.input_size, self.bbox_enlarge)
        visible = sample.visible.copy()
        in_picture = sample.in_picture.copy()
        if self.augment is not None:
            if hasattr(self.augment, "set_random_seed"):
                self.augment.set_random_seed(item_seed(self.seed, self.epoch, index))
            out = self.augment(image=image, keypoints=lms, bboxes=np.array([[0, 0, w, h]], np.float32))
            image = out["image"]
            lms = np.asarray(out["keypoints"], np.float32).reshape(-1, 2)[:, :2]
            if lms.shape[0] != len(visible):
                raise DataError(sample.source, f"augmentation returned {lms.shape[0]} keypoints, expected 8")
            ah, aw = image.shape[:2]
            if (aw, ah) != (w, h):  # e.g. a rotation that enlarged the canvas
                lms = (lms + 0.5) * np.array([w / aw, h / ah], np.float32) - 0.5
                image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
        inside = (lms[:, 0] >= 0) & (lms[:, 0] <= w - 1) & (lms[:, 1] >= 0) & (lms[:, 1] <= h - 1)
        visible = (visible.astype(bool) & inside).astype(np.uint8)
        in_picture = (in_picture.astype(bool) & inside).astype(np.uint8)
        return image, lms.astype(np.float32), visible, in_picture, sample

    def _jittered_bbox(self, bbox: np.ndarray, index: int) -> np.ndarray:
        rng = np.random.default_rng([item_seed(self.seed, self.epoch, index), 0xB0B])
        x1, y1, x2, y2 = (float(v) for v in bbox)
        bw, bh = x2 - x1, y2 - y1
        d = rng.uniform(-self.bbox_jitter, self.bbox_jitter, 4) * np.array([bw, bh, bw, bh])
        return np.array([x1 + d[0], y1 + d[1], x2 + d[2], y2 + d[3]], np.float32)

    def _load(self, index: int) -> dict[str, Any]:
        repairs = ProblemReport()
        image, lms, visible, in_picture, sample = self.prepare(index, repairs)
        tensor = torch.from_numpy(((image.astype(np.float32) - self._mean) / self._std).transpose(2, 0, 1).copy())
        item: dict[str, Any] = {
            "image": tensor,
            "heatmaps": torch.from_numpy(self.codec.encode(lms, visible)),
            "landmarks": torch.from_numpy(lms),
            "visible": torch.from_numpy(visible.astype(np.float32)),
            "in_picture": torch.from_numpy(in_picture.astype(np.float32)),
            "category": torch.tensor(sample.category, dtype=torch.long),
            "index": index,
            "repairs": [f"{p.where}: {p.problem}" for p in repairs.warnings],
        }
        if sample.attributes is not None:
            # DeepFashion: 1 present -> 1, -1 absent -> 0, 0 unknown -> -1 (ignored by the loss).
            attrs = np.where(sample.attributes > 0, 1, np.where(sample.attributes < 0, 0, -1))
            item["attributes"] = torch.from_numpy(attrs.astype(np.int64))
        return item


def item_image(ds: LandmarkDataset, index: int) -> torch.Tensor:
    """The (3, H, W) input tensor of item ``index``; raises the sample's error when it is bad."""
    item = ds[index]
    if item is None or "image" not in item:
        raise DataError(str(ds.annotations[index].source), str((item or {}).get("skipped", "bad sample")))
    return item["image"]  # type: ignore[no-any-return]


def collate_skip(batch: list[dict[str, Any] | None]) -> dict[str, Any]:
    """Collate, dropping items a ``skip`` dataset marked bad; their messages go to ``batch["skipped"]`` and the good
    items' repairs to ``batch["repairs"]`` (both lists of ``"where: problem"``)."""
    good = [dict(b) for b in batch if b is not None and "skipped" not in b]
    skipped = [str(b["skipped"]) for b in batch if b is not None and "skipped" in b]
    repairs = [msg for b in good for msg in b.pop("repairs", [])]
    out: dict[str, Any] = default_collate(good) if good else {}
    out["skipped"] = skipped
    out["repairs"] = repairs
    return out


def record_problems(batch: dict[str, Any], report: ProblemReport) -> None:
    """Add a batch's skipped samples (errors) and repairs (warnings) to ``report``."""
    for msg in batch.get("skipped", []):
        where, _, problem = msg.partition(": ")
        report.error(where, problem)
    for msg in batch.get("repairs", []):
        where, _, problem = msg.partition(": ")
        report.warn(where, problem)
