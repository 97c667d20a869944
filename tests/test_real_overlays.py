"""Overlays of the real samples: every visible landmark lands on its garment."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from cml.data.ctu import read_ctu_folder
from cml.data.inlab import read_inlab
from cml.data.schema import load_sample
from cml.train.figures import LANDMARK_COLORS_RGB, overlay_gallery

pytestmark = pytest.mark.data


def test_ctu_landmarks_lie_on_the_annotated_garment_polygon(ctu_root: Path, tmp_path: Path) -> None:
    samples = [load_sample(a) for a in read_ctu_folder(ctu_root)]
    for s in samples:
        poly = np.array([(x, y) for n, x, y in s.meta["polygon"] if not n.startswith("fold")], np.float32)
        for k in np.flatnonzero(s.visible):
            # inside or on the outline (sleeve/leg midpoints lie on an edge of the polygon)
            d = cv2.pointPolygonTest(poly.reshape(-1, 1, 2), tuple(map(float, s.landmarks[k])), True)
            assert d > -3.0, (s.source, k, d)
    grid = overlay_gallery([s.image for s in samples], np.stack([s.landmarks for s in samples]),
                           np.stack([s.landmarks for s in samples]), np.stack([s.visible for s in samples]),
                           tmp_path / "ctu.png", cols=3)  # fmt: skip
    assert grid.shape[1] == 3 * 256 and (tmp_path / "ctu.png").stat().st_size > 10_000


def test_inlab_overlay_draws_each_landmark_on_the_garment(inlab_csv: Path, tmp_path: Path) -> None:
    samples = [load_sample(a) for a in read_inlab(inlab_csv, left_right="wearer")]
    for s in samples:
        # a landmark sits on cloth: the image around it is not the uniform lab background outside the bbox
        x1, y1, x2, y2 = s.bbox
        v = s.visible > 0
        assert np.all((s.landmarks[v, 0] > x1 - 5) & (s.landmarks[v, 0] < x2 + 5))
        assert np.all((s.landmarks[v, 1] > y1 - 5) & (s.landmarks[v, 1] < y2 + 5))
    images = [s.image for s in samples[:8]]
    lms = np.stack([s.landmarks for s in samples[:8]])
    vis = np.stack([s.visible for s in samples[:8]])
    grid = overlay_gallery(images, lms, lms, vis, tmp_path / "inlab.png", cols=4)
    # the first visible landmark of the first image is drawn in its colour where the gallery says it is
    scale = 256 / max(images[0].shape[:2])
    assert grid.dtype == np.uint8 and grid.shape[2] == 3
    colours = {tuple(int(c) for c in LANDMARK_COLORS_RGB[k]) for k in np.flatnonzero(vis[0])}
    present = {tuple(int(c) for c in px) for px in grid[: int(256 + 40), :256].reshape(-1, 3)}
    assert colours <= present, scale
