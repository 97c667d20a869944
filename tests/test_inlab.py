"""In-Lab CSV reader: the 20 real rows, the left/right convention, and bad rows."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest

from cml.data.errors import DataError, ProblemReport
from cml.data.inlab import read_inlab
from cml.data.schema import load_sample
from cml.data.tables import FLIP_INDICES

pytestmark = pytest.mark.data


def test_all_real_rows_parse_into_the_schema(inlab_csv: Path) -> None:
    report = ProblemReport()
    anns = read_inlab(inlab_csv, left_right="wearer", report=report)
    assert len(anns) == 20
    assert {a.category_name for a in anns} == {"Tee", "Sweater", "Tank", "Jacket", "Jeans"}
    for ann in anns:
        s = load_sample(ann, report)
        assert s.image.shape == (720, 960, 3)
        assert s.landmarks.shape == (8, 2) and s.landmarks.dtype == np.float32
        x1, y1, x2, y2 = s.bbox
        v = s.visible > 0
        # every visible landmark lies on the garment's bounding box (within a small margin)
        assert np.all((s.landmarks[v, 0] >= x1 - 5) & (s.landmarks[v, 0] <= x2 + 5))
        assert np.all((s.landmarks[v, 1] >= y1 - 5) & (s.landmarks[v, 1] <= y2 + 5))
        assert not np.any(s.landmarks[s.in_picture == 0])  # placeholders zeroed
    assert not report.errors
    # upper-body garments have collar, sleeve and hem; trousers waistline and hem
    jeans = [a for a in anns if a.category_name == "Jeans"]
    assert all(list(a.visible) == [0, 0, 0, 0, 1, 1, 1, 1] for a in jeans)


def test_wearer_convention_is_swapped_to_image_left(inlab_csv: Path) -> None:
    as_image = read_inlab(inlab_csv, left_right="image")
    as_wearer = read_inlab(inlab_csv, left_right="wearer")
    for a, b in zip(as_image, as_wearer, strict=True):
        np.testing.assert_array_equal(b.landmarks, a.landmarks[list(FLIP_INDICES)])
        # garments face the camera: after the swap every left landmark is left of its right partner
        for left in (0, 2, 4, 6):
            if b.visible[left] and b.visible[left + 1]:
                assert b.landmarks[left, 0] < b.landmarks[left + 1, 0]
    with pytest.raises(ValueError, match="left_right"):
        read_inlab(inlab_csv, left_right="mirror")  # type: ignore[arg-type]


def _copy_with_rows(src: Path, dst: Path, edit) -> Path:
    dst.mkdir()
    shutil.copytree(src.parent / "images", dst / "images")
    rows = list(csv.DictReader(src.open()))
    edit(rows)
    with (dst / "info.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    return dst / "info.csv"


def test_bad_rows_name_file_and_line(inlab_csv: Path, tmp_path: Path) -> None:
    def edit(rows: list[dict]) -> None:
        rows[3]["lm_lc_x"] = "nan"  # a Tee: the collar is in the picture
        rows[4]["category_name"] = "Poncho"  # disagrees with label
        rows[5]["image_name"] = "missing.jpg"
        rows[6]["x_2"] = ""  # truncated

    bad = _copy_with_rows(inlab_csv, tmp_path / "bad", edit)
    with pytest.raises(DataError, match=r"info.csv:5: column lm_lc_x: value is nan"):
        read_inlab(bad, left_right="wearer")
    report = ProblemReport()
    anns = read_inlab(bad, left_right="wearer", report=report, on_error="skip")
    assert len(anns) == 16 and len(report.errors) == 4
    text = "\n".join(f"{p.where}: {p.problem}" for p in report.errors)
    assert "info.csv:6: category_label 15 disagrees with category_name 'Poncho'" in text
    assert "info.csv:7: image 'missing.jpg' not found" in text
    assert "info.csv:8: empty or missing value in column x_2" in text


def test_images_in_the_csv_folder_are_found(inlab_csv: Path, tmp_path: Path) -> None:
    (tmp_path / "flat").mkdir()
    for p in (inlab_csv.parent / "images").iterdir():
        shutil.copy(p, tmp_path / "flat" / p.name)
    shutil.copy(inlab_csv, tmp_path / "flat" / "info.csv")
    assert len(read_inlab(tmp_path / "flat", left_right="wearer")) == 20
