"""Geometric augmentations that carry landmarks exactly, and :func:`build_augment` that composes them.

* :mod:`cml.data.transforms.rotate`: :class:`RandomRotate` (rotation on an enlarged canvas).
* :mod:`cml.data.transforms.elastic`: :class:`ElasticWarp` (the paper's elastic warp) and its closed-form field.
* :mod:`cml.data.transforms.photometric`: :func:`build_photometric` (grey, colour, noise, blur, JPEG).

Both are albumentations-2.0.8 ``DualTransform`` s for a ``Compose`` built with
``A.KeypointParams(format="xy", remove_invisible=False)``. They never drop or reorder keypoints: a landmark that
leaves the image keeps its (outside) coordinates and the caller marks it invisible.
"""

from __future__ import annotations

from typing import Any

import albumentations as A

from cml.data.transforms.elastic import (
    ElasticWarp,
    GaussianImpulseField,
    apply_maps,
    perimeter_points,
    sample_bilinear,
    sample_elastic_field,
    warp_with_landmarks,
)
from cml.data.transforms.photometric import PHOTOMETRIC_KEYS, build_photometric
from cml.data.transforms.rotate import RandomRotate, rotation_matrix

__all__ = [
    "ElasticWarp",
    "GaussianImpulseField",
    "PHOTOMETRIC_KEYS",
    "RandomRotate",
    "apply_maps",
    "build_augment",
    "build_photometric",
    "perimeter_points",
    "rotation_matrix",
    "sample_bilinear",
    "sample_elastic_field",
    "warp_with_landmarks",
]


def build_augment(
    rotation: dict[str, Any] | None = None,
    elastic: dict[str, Any] | None = None,
    seed: int | None = None,
    photometric: dict[str, Any] | None = None,
) -> A.Compose:
    """The augmentation pipeline: :class:`RandomRotate`, :class:`ElasticWarp`, then the image-only photometric
    transforms (:func:`build_photometric`); any may be omitted.

    Call it as ``aug(image=img, keypoints=lms, bboxes=[bbox])`` with ``lms (K, 2)`` pixels and ``bbox`` pascal_voc
    ``(x1, y1, x2, y2)``; the result's ``keypoints`` has the same K rows in the same order (mark those outside the
    output image invisible yourself). The bbox list may be empty (then rotation is about the image centre).
    albumentations clips a returned bbox to the output image and drops one that ends up entirely outside.

    Args:
        rotation: keyword arguments of :class:`RandomRotate` (``limit_deg``, ``p``, ``expand``, ``border_value``),
            or None for no rotation.
        elastic: keyword arguments of :class:`ElasticWarp` (``n_samples``, ``alpha``, ``sigma``, ``p``, ...), or
            None for no warp.
        photometric: probabilities per kind for :func:`build_photometric`, or None.
        seed: seed of every random stream (None: from the OS). DataLoader workers need streams of their own: use
            :class:`cml.data.dataset.LandmarkDataset`, which reseeds ``aug.set_random_seed`` per item from
            ``(seed, epoch, index)``.
    """
    transforms: list[A.BasicTransform] = []
    for name, cls, kwargs in (("rotation", RandomRotate, rotation), ("elastic", ElasticWarp, elastic)):
        if kwargs is None:
            continue
        try:
            transforms.append(cls(**dict(kwargs)))
        except TypeError as err:
            raise ValueError(f"build_augment: bad {name} config {dict(kwargs)}: {err}") from err
    if photometric:
        transforms.extend(build_photometric(dict(photometric)))
    return A.Compose(
        transforms,
        keypoint_params=A.KeypointParams(format="xy", remove_invisible=False),
        bbox_params=A.BboxParams(format="pascal_voc", label_fields=[]),
        seed=seed,
    )
