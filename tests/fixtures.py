"""Tiny test inputs: In-Lab-format datasets of drawn garments (written by the tests, never committed), NE results."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np

from cml.data.tables import LANDMARK_KEYS, category_index
from cml.metrics import NEResult, normalized_error


def write_inlab_dataset(
    root: Path, n: int = 12, size: int = 96, seed: int = 0, splits: tuple[str, ...] = ("train", "train", "val")
) -> Path:
    """Draw ``n`` tee/trouser silhouettes with their landmarks; writes ``info.csv``, ``images/``, ``manifest.json``."""
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True, exist_ok=True)
    cols = ["image_name", "x_1", "y_1", "x_2", "y_2", "evaluation_status", "category_label", "category_name",
            "category_type"]  # fmt: skip
    cols += [f"lm_{k}_{c}" for k in LANDMARK_KEYS for c in ("x", "y")]
    cols += [f"lm_{k}_vis" for k in LANDMARK_KEYS] + [f"lm_{k}_in_pic" for k in LANDMARK_KEYS]
    rows = []
    for i in range(n):
        img = np.full((size, size, 3), 230, np.uint8)
        s = size * rng.uniform(0.55, 0.75)
        cx, cy = size / 2 + rng.uniform(-4, 4), size / 2 + rng.uniform(-4, 4)
        tee = i % 2 == 0
        lms = np.zeros((8, 2))
        vis = np.zeros(8, int)
        if tee:
            lms[[0, 1, 2, 3, 6, 7]] = [
                [cx - 0.12 * s, cy - 0.45 * s], [cx + 0.12 * s, cy - 0.45 * s],
                [cx - 0.48 * s, cy - 0.15 * s], [cx + 0.48 * s, cy - 0.15 * s],
                [cx - 0.3 * s, cy + 0.45 * s], [cx + 0.3 * s, cy + 0.45 * s],
            ]  # fmt: skip
            vis[[0, 1, 2, 3, 6, 7]] = 1
            poly = lms[[0, 2, 6, 7, 3, 1]]
        else:
            lms[[4, 5, 6, 7]] = [[cx - 0.25 * s, cy - 0.45 * s], [cx + 0.25 * s, cy - 0.45 * s],
                                 [cx - 0.2 * s, cy + 0.45 * s], [cx + 0.2 * s, cy + 0.45 * s]]  # fmt: skip
            vis[[4, 5, 6, 7]] = 1
            poly = np.array([lms[4], lms[5], lms[7] + [0.08 * s, 0], [cx, cy], lms[6] - [0.08 * s, 0]])
        colour = tuple(int(c) for c in rng.integers(20, 200, 3))
        cv2.fillPoly(img, [np.round(poly).astype(np.int32)], colour)
        name = f"g{i:04d}.png"
        cv2.imwrite(str(root / "images" / name), img)
        x1, y1 = poly.min(0) - 2
        x2, y2 = poly.max(0) + 2
        cat = "Tee" if tee else "Jeans"
        row = [name, x1, y1, x2, y2, splits[i % len(splits)], float(category_index(cat)), cat, 0.0 if tee else 1.0]
        row += [v for p in lms for v in p] + list(vis) + list(vis)
        rows.append(row)
    with (root / "info.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(rows)
    (root / "manifest.json").write_text(json.dumps({"left_right": "image", "generator": "tests.fixtures"}))
    return root


def tiny_ne(offset_px: float) -> NEResult:
    """One 100 x 100 image, L.Col and R.Hem visible, both predicted ``offset_px`` to the right."""
    true = np.zeros((1, 8, 2))
    true[0, 0] = [20, 20]
    true[0, 7] = [80, 90]
    pred = true.copy()
    pred[0, [0, 7], 0] += offset_px
    visible = np.zeros((1, 8))
    visible[0, [0, 7]] = 1
    return normalized_error(pred, true, visible, (100, 100))
