"""DeepFashion readers on small fixture files written in exactly the published formats."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cml.data.deepfashion import read_deepfashion
from cml.data.errors import DataError, ProblemReport
from cml.data.readers import detect_format, read_dataset
from cml.data.schema import load_sample
from cml.data.tables import CATEGORY_NAMES, DEEPFASHION_CATEGORIES
from tests.conftest import write_image

# (name, category label 1-based, clothes type, bbox, landmark triples)
ROWS = [
    ("img/Sheer_Blouse/img_00000001.jpg", 3, 1, (10, 12, 90, 110),
     [(0, 30, 20), (0, 60, 21), (1, 15, 50), (0, 80, 52), (0, 25, 100), (2, 0, 0)]),
    ("img/Slim_Jeans/img_00000002.jpg", 26, 2, (20, 5, 80, 118),
     [(0, 30, 10), (0, 70, 11), (0, 35, 115), (0, 66, 116)]),
    ("img/Maxi_Dress/img_00000003.jpg", 41, 3, (5, 5, 95, 115),
     [(0, 40, 10), (0, 60, 10), (0, 20, 30), (0, 80, 30), (0, 35, 60), (0, 65, 60), (0, 30, 110), (1, 70, 110)]),
]  # fmt: skip
PARTITION = ["train", "val", "test"]


def write_fixture(root: Path, *, fld: bool = False, rows: list = ROWS, landmark_lines: list[str] | None = None) -> None:
    anno = root / "Anno"
    anno.mkdir(parents=True)
    (root / "Eval").mkdir()
    n = len(rows)
    cloth = [f"{name:<29}{t}" for name, t in DEEPFASHION_CATEGORIES]
    (anno / "list_category_cloth.txt").write_text("50\ncategory_name  category_type\n" + "\n".join(cloth) + "\n")
    (anno / "list_category_img.txt").write_text(
        f"{n}\nimage_name  category_label\n" + "".join(f"{r[0]}    {r[1]}\n" for r in rows)
    )
    (anno / "list_bbox.txt").write_text(
        f"{n}\nimage_name  x_1  y_1  x_2  y_2\n"
        + "".join(f"{r[0]}  {r[3][0]:03d} {r[3][1]:03d} {r[3][2]:03d} {r[3][3]:03d}\n" for r in rows)
    )
    head = "image_name  clothes_type  " + ("variation_type  " if fld else "")
    head += "  ".join(f"landmark_visibility_{i}  landmark_location_x_{i}  landmark_location_y_{i}" for i in range(1, 9))
    if landmark_lines is None:
        landmark_lines = []
        for r in rows:
            triples = "  ".join(f"{v} {x:03d} {y:03d}" for v, x, y in r[4])
            landmark_lines.append(f"{r[0]}  {r[2]}  " + ("1  " if fld else "") + triples)
    (anno / "list_landmarks.txt").write_text(f"{n}\n{head}\n" + "\n".join(landmark_lines) + "\n")
    attrs = []
    for i, r in enumerate(rows):
        a = -np.ones(1000, int)
        a[i] = 1
        attrs.append(f"{r[0]}  " + " ".join(str(v) for v in a))
    (anno / "list_attr_img.txt").write_text(f"{n}\nimage_name  attribute_labels\n" + "\n".join(attrs) + "\n")
    (root / "Eval" / "list_eval_partition.txt").write_text(
        f"{n}\nimage_name  evaluation_status\n" + "".join(f"{r[0]}  {PARTITION[i % 3]}\n" for i, r in enumerate(rows))
    )
    for i, r in enumerate(rows):
        write_image(root / r[0], 100, 120, seed=i)


def test_category_benchmark_parses_into_the_schema(tmp_path: Path) -> None:
    write_fixture(tmp_path)
    assert detect_format(tmp_path) == "deepfashion"
    anns = read_deepfashion(tmp_path)
    assert len(anns) == 3
    blouse, jeans, dress = anns
    assert blouse.category_name == "Blouse" and jeans.category_name == "Jeans" and dress.category_name == "Dress"
    # upper body: 6 landmarks fill collar, sleeve, hem slots; waistline empty
    np.testing.assert_array_equal(blouse.in_picture, [1, 1, 1, 1, 0, 0, 1, 0])
    np.testing.assert_array_equal(blouse.visible, [1, 1, 0, 1, 0, 0, 1, 0])  # flag 1 = occluded, 2 = cut off
    np.testing.assert_allclose(blouse.landmarks[2], [15, 50])  # occluded keeps its real position
    np.testing.assert_allclose(blouse.landmarks[7], [0, 0])  # cut off: not in the picture
    # lower body: waistline and hem slots
    np.testing.assert_array_equal(jeans.visible, [0, 0, 0, 0, 1, 1, 1, 1])
    np.testing.assert_allclose(jeans.landmarks[4:], [[30, 10], [70, 11], [35, 115], [66, 116]])
    assert dress.visible.sum() == 7
    np.testing.assert_allclose(blouse.bbox, [10, 12, 90, 110])
    assert [a.split for a in anns] == PARTITION
    assert blouse.attributes is not None and blouse.attributes.shape == (1000,)
    assert blouse.attributes[0] == 1 and blouse.attributes[1] == -1
    sample = load_sample(blouse)
    assert sample.image.shape == (120, 100, 3) and sample.image.dtype == np.uint8
    assert CATEGORY_NAMES[sample.category] == "Blouse"


def test_split_filter(tmp_path: Path) -> None:
    write_fixture(tmp_path)
    assert [a.category_name for a in read_dataset(tmp_path, split="val")] == ["Jeans"]


def test_fashion_landmark_detection_benchmark_has_a_variation_column(tmp_path: Path) -> None:
    write_fixture(tmp_path, fld=True)
    assert detect_format(tmp_path) == "fld"
    anns = read_dataset(tmp_path)
    assert len(anns) == 3 and all(a.category == -1 for a in anns)
    np.testing.assert_allclose(anns[1].landmarks[4], [30, 10])


def test_truncated_landmark_line_names_file_and_line(tmp_path: Path) -> None:
    lines = [
        f"{ROWS[0][0]}  1  0 030 020  0 060 021",  # upper body needs 6 triples
        f"{ROWS[1][0]}  2  0 030 010  0 070 011  0 035 115  0 066 116",
        f"{ROWS[2][0]}  3  " + "  ".join("0 040 010" for _ in range(8)),
    ]
    write_fixture(tmp_path, landmark_lines=lines)
    with pytest.raises(DataError) as e:
        read_deepfashion(tmp_path)
    assert "list_landmarks.txt:3" in str(e.value) and "triples" in str(e.value)
    report = ProblemReport()
    anns = read_deepfashion(tmp_path, report=report, on_error="skip")
    assert len(anns) == 2 and len(report.errors) == 1 and "list_landmarks.txt:3" in report.errors[0].where


def test_bad_values_are_clear_errors(tmp_path: Path) -> None:
    rows = [list(r) for r in ROWS]
    rows[1][3] = (80, 5, 20, 118)  # negative width
    rows[2][1] = 77  # unknown category
    write_fixture(tmp_path, rows=rows)
    report = ProblemReport()
    anns = read_deepfashion(tmp_path, report=report, on_error="skip")
    assert len(anns) == 1
    problems = " | ".join(f"{p.where}: {p.problem}" for p in report.errors)
    assert "empty or negative bbox" in problems and "list_landmarks.txt:4" in problems
    assert "category label 77" in problems and "list_category_img.txt:5" in problems


def test_nan_coordinate_and_wrong_count_line(tmp_path: Path) -> None:
    lines = [
        f"{ROWS[0][0]}  1  " + "  ".join(["0 nan 020"] + ["0 030 020"] * 5),
        f"{ROWS[1][0]}  2  0 030 010  0 070 011  0 035 115  0 066 116",
        f"{ROWS[2][0]}  3  " + "  ".join("0 040 010" for _ in range(8)),
    ]
    write_fixture(tmp_path, landmark_lines=lines)
    with pytest.raises(DataError, match=r"list_landmarks.txt:3: coordinate is not finite"):
        read_deepfashion(tmp_path)
    other = tmp_path / "other"
    write_fixture(other)
    p = other / "Anno" / "list_bbox.txt"
    p.write_text(p.read_text().replace("3\n", "4\n", 1))
    with pytest.raises(DataError, match=r"list_bbox.txt:1: count line says 4"):
        read_deepfashion(other)


def test_landmark_outside_the_image_and_corrupt_image(tmp_path: Path) -> None:
    rows = [list(r) for r in ROWS]
    rows[0][4] = [(0, 30, 20), (0, 60, 21), (0, 15, 50), (0, 80, 52), (0, 25, 400), (0, 1, 1)]  # y=400 > 120
    rows[1][3] = (20, 5, 101, 118)  # bbox one pixel past the right edge: repaired
    write_fixture(tmp_path, rows=rows)
    anns = read_deepfashion(tmp_path)
    with pytest.raises(DataError, match=r"list_landmarks.txt:3: landmark\(s\) \[6\]"):
        load_sample(anns[0])
    report = ProblemReport()
    sample = load_sample(anns[1], report)
    assert sample.bbox[2] == 100 and len(report.warnings) == 1 and not report.errors
    (tmp_path / ROWS[2][0]).write_bytes(b"\xff\xd8 not really a jpeg")
    with pytest.raises(DataError, match=r"img_00000003.jpg: image file is corrupt"):
        load_sample(anns[2])
