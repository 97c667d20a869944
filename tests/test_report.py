"""Report artefacts: exact table layout, metrics.json round trip and schema, compare_runs, PNG plots and overlays."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from cml.metrics import NEResult, cross_dataset_topk, normalized_error
from cml.train.report import (
    GALLERY_TITLE_H,
    LANDMARK_COLORS_RGB,
    accuracy_table_markdown,
    build_metrics,
    compare_runs,
    ne_table_markdown,
    overlay_gallery,
    plot_confusion_matrix,
    plot_loss_curves,
    plot_ne_per_landmark,
    read_metrics_json,
    write_metrics_json,
)

NAN = float("nan")
HEADER = "| Method | L.Col | R.Col | L.Slv | R.Slv | L.Wst | R.Wst | L.Hem | R.Hem | Avg. |"
RULE = "|:---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"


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


def read_png_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None, f"{path} is not a readable PNG"
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def test_ne_table_layout_is_the_papers() -> None:
    rows = {
        "none": [0.1, 0.2, NAN, 0.4, 0.5, 0.6, 0.7, 0.8],  # Avg. = mean of the 7 numbers = 3.3 / 7
        "R & EW": [0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.0512],  # 9 values: Avg. given
    }
    expected = "\n".join(
        [
            "### In-Lab test",
            "",
            HEADER,
            RULE,
            "| none | 0.1000 | 0.2000 | – | 0.4000 | 0.5000 | 0.6000 | 0.7000 | 0.8000 | 0.4714 |",
            "| R & EW | 0.0500 | 0.0500 | 0.0500 | 0.0500 | 0.0500 | 0.0500 | 0.0500 | 0.0500 | 0.0512 |",
            "",
        ]
    )
    assert ne_table_markdown(rows, title="In-Lab test") == expected


def test_ne_table_from_results_and_bold_best() -> None:
    rows = {"a": tiny_ne(10.0), "b": tiny_ne(5.0)}  # NE 0.1 and 0.05 at L.Col and R.Hem, nothing elsewhere
    lines = ne_table_markdown(rows, bold_best=True).splitlines()
    assert lines[0] == HEADER
    assert lines[2] == "| a | 0.1000 | – | – | – | – | – | – | 0.1000 | 0.1000 |"
    assert lines[3] == "| b | **0.0500** | – | – | – | – | – | – | **0.0500** | **0.0500** |"
    with pytest.raises(ValueError, match="'short'.*7 values"):
        ne_table_markdown({"short": [0.1] * 7})


def test_accuracy_table_layout() -> None:
    text = accuracy_table_markdown({"df": {1: 0.5, 3: 0.875}, "ctu": {"1": 0.25, "3": None}}, ks=(1, 3, 5))
    assert text.splitlines() == [
        "| Method | Top-1 (%) | Top-3 (%) | Top-5 (%) |",
        "|:---|---:|---:|---:|",
        "| df | 50.00 | 87.50 | – |",
        "| ctu | 25.00 | – | – |",
    ]


def test_metrics_json_turns_nan_into_null_and_numpy_into_python(tmp_path: Path) -> None:
    ne = tiny_ne(10.0)
    metrics = build_metrics(
        "inlab",
        ne=ne,
        swap_if_better=True,
        topk={1: np.float32(0.5), 3: np.float64(1.0)},
        extra={"sizes": np.array([224, 224]), "loss": np.float32(NAN)},
    )
    path = write_metrics_json(tmp_path / "run" / "metrics.json", metrics)
    raw = json.loads(path.read_text())  # strict JSON: no NaN tokens
    assert raw["ne"]["per_landmark"] == [0.1, None, None, None, None, None, None, 0.1]
    assert raw["ne"]["average"] == pytest.approx(0.1) and raw["ne"]["counts"] == [1, 0, 0, 0, 0, 0, 0, 1]
    assert raw["ne"]["swap_if_better"] is True and raw["ne"]["num_swapped"] == 0
    assert raw["topk"] == {"1": 0.5, "3": 1.0} and raw["num_samples"] == 1
    assert raw["extra"] == {"sizes": [224, 224], "loss": None}
    assert read_metrics_json(path) == raw
    assert "NaN" not in path.read_text()
    assert [p.name for p in path.parent.iterdir()] == ["metrics.json"]  # no temporary file left behind


def test_metrics_json_schema_is_enforced(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown key"):
        write_metrics_json(tmp_path / "m.json", {**build_metrics("ctu"), "top_k": {"1": 0.5}})
    with pytest.raises(ValueError, match="dataset"):
        build_metrics("")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema": "cml.metrics/1", "dataset": "x", "ne": {"per_landmark": [0.1], "average": 1}}))
    with pytest.raises(ValueError, match=r"bad\.json.*per_landmark"):
        read_metrics_json(bad)
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"bad\.json.*not valid JSON"):
        read_metrics_json(bad)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        read_metrics_json(tmp_path / "nowhere" / "metrics.json")
    assert not (tmp_path / "m.json").exists()


def test_compare_runs_builds_one_table_from_two_runs(tmp_path: Path) -> None:
    none_dir, rew_dir = tmp_path / "none", tmp_path / "R_EW"
    write_metrics_json(none_dir / "metrics.json", build_metrics("inlab", ne=tiny_ne(10.0), topk={1: 0.5, 3: 0.75}))
    cross = cross_dataset_topk(np.array([[0.0, 2.0, 1.0], [1.0, 0.0, 0.0]]), [(1,), ()], ks=(1,))
    write_metrics_json(rew_dir / "metrics.json", build_metrics("inlab", ne=tiny_ne(5.0), cross_topk=cross))
    text = compare_runs([none_dir, rew_dir], names=["none", "R & EW"])
    lines = text.splitlines()
    assert lines[:6] == [
        "### Normalized error — inlab",
        "",
        HEADER,
        RULE,
        "| none | 0.1000 | – | – | – | – | – | – | 0.1000 | 0.1000 |",
        "| R & EW | **0.0500** | – | – | – | – | – | – | **0.0500** | **0.0500** |",
    ]
    assert "| none | 50.00 | 75.00 |" in lines  # category accuracy: only the first run has it
    assert "| R & EW | – | – |" in lines
    assert "| R & EW | 100.00 | 1 | 1 |" in lines  # cross-dataset: top-1, evaluated, excluded (the empty set)
    assert "| none | – | – | – |" in lines
    default_names = compare_runs([none_dir, rew_dir / "metrics.json"]).splitlines()
    assert default_names[4].startswith("| none |") and default_names[5].startswith("| R_EW |")
    with pytest.raises(FileNotFoundError, match="missing"):
        compare_runs([none_dir, tmp_path / "missing"])
    with pytest.raises(ValueError, match="1 names for 2 runs"):
        compare_runs([none_dir, rew_dir], names=["x"])


def test_compare_runs_marks_rows_with_their_dataset_when_they_differ(tmp_path: Path) -> None:
    write_metrics_json(tmp_path / "a" / "metrics.json", build_metrics("ctu", ne=tiny_ne(1.0)))
    write_metrics_json(tmp_path / "b" / "metrics.json", build_metrics("inlab", ne=tiny_ne(1.0)))
    lines = compare_runs([tmp_path / "a", tmp_path / "b"]).splitlines()
    assert lines[0] == "### Normalized error — several datasets"
    assert lines[4].startswith("| a [ctu] | ") and lines[5].startswith("| b [inlab] | ")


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
