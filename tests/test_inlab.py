"""In-Lab CSV: the column list and row writer, the reader on the 20 real rows, the left/right convention, bad rows."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest

from cml.data.errors import DataError, ProblemReport
from cml.data.inlab import CSV_COLUMNS, NUM_ATTRIBUTES, csv_row, read_inlab, write_inlab_csv
from cml.data.schema import load_sample
from cml.data.tables import FLIP_INDICES, NO_CATEGORY, category_index
from tests.conftest import write_image


@pytest.mark.data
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


@pytest.mark.data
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


@pytest.mark.data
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


@pytest.mark.data
def test_images_in_the_csv_folder_are_found(inlab_csv: Path, tmp_path: Path) -> None:
    (tmp_path / "flat").mkdir()
    for p in (inlab_csv.parent / "images").iterdir():
        shutil.copy(p, tmp_path / "flat" / p.name)
    shutil.copy(inlab_csv, tmp_path / "flat" / "info.csv")
    assert len(read_inlab(tmp_path / "flat", left_right="wearer")) == 20


# ------------------------------------------------------------------------------------------ columns and writer
@pytest.mark.data
def test_columns_match_the_inlab_csv(inlab_csv: Path) -> None:
    with inlab_csv.open() as f:
        assert next(csv.reader(f)) == CSV_COLUMNS


def test_written_rows_read_back_as_written(tmp_path: Path) -> None:
    write_image(tmp_path / "images" / "a.jpg", 64, 48)
    write_image(tmp_path / "images" / "b.png", 64, 48)
    lms = np.array([[10.25, 5.5], [30.75, 5.5], [0, 0], [0, 0], [0, 0], [0, 0], [12.0, 40.125], [33.0, 41.0]])
    vis = np.array([1, 1, 0, 0, 0, 0, 0, 1])
    inpic = np.array([1, 1, 0, 0, 0, 0, 1, 1])  # left hem in the picture but hidden: coordinates kept
    attrs = np.zeros(NUM_ATTRIBUTES, int)
    attrs[[3, 999]] = 1
    tee = category_index("Tee")
    rows = [csv_row("a.jpg", (2, 1.5, 60, 47), "val", tee, 0, lms, vis, inpic, attrs),
            csv_row("b.png", [0.0, 0.0, 64.0, 48.0], "train", NO_CATEGORY, 2, np.zeros((8, 2)), np.zeros(8),
                    np.zeros(8))]  # fmt: skip
    assert rows[0][:9] == ["a.jpg", "2.0", "1.5", "60.0", "47.0", "val", f"{tee}.0", "Tee", "0.0"]
    assert rows[1][6:9] == ["-1.0", "none", "2.0"]
    path = write_inlab_csv(tmp_path / "info.csv", rows)
    assert [p.name for p in tmp_path.iterdir() if p.is_file()] == ["info.csv"]  # no temporary file left
    a, b = read_inlab(path, left_right="image")
    np.testing.assert_allclose(a.landmarks, np.round(lms, 2), atol=1e-5)
    assert a.visible.tolist() == vis.tolist() and a.in_picture.tolist() == inpic.tolist()
    assert a.bbox.tolist() == [2.0, 1.5, 60.0, 47.0] and a.category == tee and a.split == "val"
    assert a.attributes is not None and np.flatnonzero(a.attributes).tolist() == [3, 999]
    assert b.category == NO_CATEGORY and b.split == "train" and not b.visible.any()


def test_the_writer_refuses_malformed_rows(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"landmarks_px must be \(8, 2\)"):
        csv_row("a.jpg", (0, 0, 1, 1), "train", 0, 0, np.zeros((7, 2)), np.zeros(8), np.zeros(8))
    with pytest.raises(ValueError, match="attributes must have 1000 entries"):
        csv_row("a.jpg", (0, 0, 1, 1), "train", 0, 0, np.zeros((8, 2)), np.zeros(8), np.zeros(8), np.zeros(5))
    good = csv_row("a.jpg", (0, 0, 1, 1), "train", 0, 0, np.zeros((8, 2)), np.zeros(8), np.zeros(8))
    with pytest.raises(ValueError, match=r"info.csv: row 1 has 10 fields, the In-Lab header 1041"):
        write_inlab_csv(tmp_path / "info.csv", [good, good[:10]])
    assert not list(tmp_path.iterdir())  # neither a half file nor a temporary one


def _tiny_rows(tmp_path: Path) -> tuple[Path, list[list[str]]]:
    from tests.fixtures import write_inlab_dataset

    root = write_inlab_dataset(tmp_path / "tiny", n=4, size=64)
    with (root / "info.csv").open(newline="") as f:
        return root, list(csv.reader(f))


def test_an_unknown_category_label_says_which_labels_exist(tmp_path: Path) -> None:
    root, rows = _tiny_rows(tmp_path)
    rows[2][rows[0].index("category_label")] = "77.0"  # the row's category_name is Jeans
    with (root / "info.csv").open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    with pytest.raises(DataError) as err:
        read_inlab(root, left_right="image")
    assert str(err.value) == (
        f"{root / 'info.csv'}:3: category_label 77 is not a category index (0..49 for DeepFashion's 50 categories, "
        f"-1 for none); category_name 'Jeans' is category {category_index('Jeans')}"
    )


def test_a_byte_that_is_not_utf8_spoils_only_its_row(tmp_path: Path) -> None:
    root, _ = _tiny_rows(tmp_path)
    lines = (root / "info.csv").read_bytes().split(b"\n")
    lines[2] = lines[2].replace(b"Jeans", b"J\xe9ans", 1)  # Latin-1 'é' on line 3
    (root / "info.csv").write_bytes(b"\n".join(lines))
    report = ProblemReport()
    anns = read_inlab(root, left_right="image", report=report, on_error="skip")
    assert len(anns) == 3
    assert [(p.where, p.problem) for p in report.errors] == [
        (f"{root / 'info.csv'}:3", "column category_name: byte 0xe9 is not UTF-8 text (save the CSV as UTF-8)")
    ]
