"""Figures: PNG plots of the requested size, overlay gallery colours at their pixels."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from cml.train.figures import (
    GALLERY_TITLE_H,
    LANDMARK_COLORS_RGB,
    overlay_gallery,
    plot_confusion_matrix,
    plot_loss_curves,
    plot_ne_per_landmark,
)
from tests.fixtures import tiny_ne


def read_png_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None, f"{path} is not a readable PNG"
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def test_confusion_matrix_png_keeps_only_classes_that_occur(tmp_path: Path) -> None:
    cm = np.zeros((5, 5), np.int64)
    cm[0, 0], cm[2, 3], cm[2, 2] = 4, 1, 3  # class 3 only ever predicted; classes 1 and 4 never occur
    path = tmp_path / "cm.png"
    kept = plot_confusion_matrix(cm, ["a", "b", "c", "d", "e"], path, figsize=(4, 3), dpi=100)
    assert kept == [0, 2, 3]
    img = read_png_rgb(path)
    assert img.shape == (300, 400, 3)
    assert img.std() > 10  # not blank
    with pytest.raises(ValueError, match="class_names"):
        plot_confusion_matrix(cm, ["a"], path)


def test_ne_and_loss_plots_have_the_requested_size(tmp_path: Path) -> None:
    plot_ne_per_landmark({"none": tiny_ne(10.0), "R": [0.05] * 8}, tmp_path / "ne.png", figsize=(8, 4), dpi=50)
    img = read_png_rgb(tmp_path / "ne.png")
    assert img.shape == (200, 400, 3) and img.std() > 10
    history = {"train/total": [(0, 2.0), (10, 1.0), (20, 0.5)], "val/total": [(10, 1.2), (20, 0.9)], "empty": []}
    plot_loss_curves(history, tmp_path / "loss.png", figsize=(6, 3), dpi=50, logy=True)
    img = read_png_rgb(tmp_path / "loss.png")
    assert img.shape == (150, 300, 3) and img.std() > 10
    with pytest.raises(ValueError, match="empty"):
        plot_loss_curves({"x": []}, tmp_path / "none.png")


def test_overlay_gallery_draws_landmark_colours_at_their_pixels(tmp_path: Path) -> None:
    images = [np.full((256, 256, 3), 128, np.uint8), np.full((256, 256, 3), 128, np.uint8)]
    images.append(np.full((64, 128, 3), 128, np.uint8))  # (H, W) = (64, 128): scaled x2, 64 px band above
    true = np.zeros((3, 8, 2))
    pred = np.zeros((3, 8, 2))
    visible = np.zeros((3, 8), np.uint8)
    true[0, 0], pred[0, 0], visible[0, 0] = (50, 60), (150, 60), 1  # L.Col, image 0
    true[0, 1], pred[0, 1] = (120, 200), (120, 200)  # R.Col, image 0, not visible: not drawn
    true[1, 3], pred[1, 3], visible[1, 3] = (200, 30), (200, 120), 1  # R.Slv, image 1
    true[2, 7], pred[2, 7], visible[2, 7] = (32, 16), (100, 40), 1  # R.Hem, image 2
    path = tmp_path / "gallery" / "overlay.png"
    out = overlay_gallery(images, pred, true, visible, path, cols=2, titles=["a", "b", "c"], tile=256)
    png = read_png_rgb(path)
    np.testing.assert_array_equal(png, out)
    cell_h = 256 + GALLERY_TITLE_H
    assert png.shape[1] == 512 and png.shape[0] > 2 * cell_h
    # true landmarks (filled circles) in their colour at their pixel: (col * 256 + x, row * cell_h + band + y)
    assert tuple(png[GALLERY_TITLE_H + 60, 50]) == LANDMARK_COLORS_RGB[0]
    assert tuple(png[GALLERY_TITLE_H + 30, 256 + 200]) == LANDMARK_COLORS_RGB[3]
    assert tuple(png[cell_h + GALLERY_TITLE_H + 64 + 2 * 16, 2 * 32]) == LANDMARK_COLORS_RGB[7]
    assert tuple(png[GALLERY_TITLE_H + 200, 120]) == (128, 128, 128)  # the invisible landmark is not drawn
    # the predicted cross and the joining line carry the landmark's colour too
    near_pred = png[GALLERY_TITLE_H + 58 : GALLERY_TITLE_H + 63, 148:153].reshape(-1, 3).astype(int)
    assert np.any(np.all(np.abs(near_pred - LANDMARK_COLORS_RGB[0]) <= 8, axis=1))
    midway = png[GALLERY_TITLE_H + 60, 100].astype(int)  # along the (anti-aliased) line, over grey 128
    assert np.all(np.abs(midway - LANDMARK_COLORS_RGB[0]) <= 24) and midway.tolist() != [128, 128, 128]
    # the legend below the grid shows all 8 colours
    legend = png[2 * cell_h :].reshape(-1, 3)
    for colour in LANDMARK_COLORS_RGB:
        assert np.any(np.all(legend == colour, axis=1)), f"legend lacks {colour}"
    assert len(set(LANDMARK_COLORS_RGB)) == 8


def test_overlay_gallery_rejects_bad_input(tmp_path: Path) -> None:
    img = np.zeros((32, 32, 3), np.uint8)
    with pytest.raises(ValueError, match="pred"):
        overlay_gallery([img], np.zeros((1, 7, 2)), np.zeros((1, 8, 2)), np.zeros((1, 8)), tmp_path / "x.png")
    with pytest.raises(ValueError, match=r"images\[0\]"):
        overlay_gallery([img[..., 0]], np.zeros((1, 8, 2)), np.zeros((1, 8, 2)), np.zeros((1, 8)), tmp_path / "x.png")
