"""Photometric augmentation for training on rendered garments: what a real camera and real fabrics add.

The simulator's garments are saturated random colours under clean light; the robot's camera sees white, grey and
black jersey, denim and prints, with sensor noise, blur and JPEG artefacts. :func:`build_photometric` returns the
image-only albumentations transforms that close that gap; they never move a landmark, so they sit after the
geometric ones in :func:`cml.data.transforms.build_augment`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import albumentations as A

from cml.data.transforms._checks import _probability

#: Keys of the ``photometric`` config and what each applies (probabilities; ranges fixed below).
PHOTOMETRIC_KEYS: tuple[str, ...] = ("gray", "color", "noise", "blur", "jpeg")


def build_photometric(cfg: Mapping[str, Any]) -> list[A.BasicTransform]:
    """Image-only transforms, in order, from probabilities per kind.

    Args:
        cfg: ``{"gray": p, "color": p, "noise": p, "blur": p, "jpeg": p}`` (missing keys: 0):
            ``gray``: desaturate fully (white/grey/black garments); ``color``: brightness, contrast and saturation
            x0.6-1.4, hue ±0.1; ``noise``: Gaussian sensor noise (std 2-8 % of the range); ``blur``: Gaussian
            (sigma 0.3-1.5 px) or motion blur (3-7 px); ``jpeg``: JPEG at quality 30-90.

    Raises:
        ValueError: for an unknown key or a probability outside [0, 1].
    """
    unknown = set(cfg) - set(PHOTOMETRIC_KEYS)
    if unknown:
        raise ValueError(f"photometric: unknown keys {sorted(unknown)}; known: {', '.join(PHOTOMETRIC_KEYS)}")
    p = {k: _probability(float(cfg.get(k, 0.0))) for k in PHOTOMETRIC_KEYS}
    out: list[A.BasicTransform] = []
    if p["gray"]:
        out.append(A.ToGray(method="desaturation", p=p["gray"]))
    if p["color"]:
        out.append(A.ColorJitter(brightness=(0.6, 1.4), contrast=(0.6, 1.4), saturation=(0.6, 1.4), hue=(-0.1, 0.1),
                                 p=p["color"]))  # fmt: skip
    if p["noise"]:
        out.append(A.GaussNoise(std_range=(0.02, 0.08), p=p["noise"]))
    if p["blur"]:
        out.append(A.OneOf([A.GaussianBlur(sigma_limit=(0.3, 1.5), p=1.0), A.MotionBlur(blur_limit=(3, 7), p=1.0)],
                           p=p["blur"]))  # fmt: skip
    if p["jpeg"]:
        out.append(A.ImageCompression(quality_range=(30, 90), p=p["jpeg"]))
    return out
