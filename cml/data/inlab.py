"""Reader for In-Lab style CSV annotations (``info.csv``), the format of the In-Lab robot set and of ``cml-synth``.

Columns (:data:`CSV_COLUMNS`, the one list of them; :func:`csv_row` and :func:`write_inlab_csv` write them):
``image_name, x_1, y_1, x_2, y_2`` (bbox px), ``evaluation_status``, ``category_label`` (0-based
DeepFashion-50 index written as a float; -1 for no category), ``category_name``, ``category_type``,
``lm_{lc,rc,ls,rs,lw,rw,lh,rh}_{x,y}``, ``lm_*_vis``, ``lm_*_in_pic``, ``attr_0..attr_999``. Images are looked up in
``images/`` beside the CSV, then in the CSV's own folder. Optional ``depth/<stem>.png`` (uint16 mm) and
``masks/<stem>.png`` beside the CSV are picked up when present.

Left/right: the published In-Lab set labels the *wearer's* left (on the image's right for a garment facing the
camera); our schema uses DeepFashion's image-left. ``left_right`` must be given explicitly:
``"wearer"`` swaps left and right through :data:`~cml.data.tables.FLIP_INDICES` while reading, ``"image"`` keeps them
(``cml-synth`` writes image-left and says so in its ``manifest.json``).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from cml.data.errors import DataError, OnError, ProblemReport, raise_or_record
from cml.data.schema import Annotation, check_annotation, empty_landmarks
from cml.data.tables import FLIP_INDICES, LANDMARK_KEYS, NO_CATEGORY, NUM_CATEGORIES, category_index, category_name
from cml.errors import UserError

LeftRight = Literal["wearer", "image"]
#: Attribute columns ``attr_0 .. attr_999`` (DeepFashion's 1000 attributes).
NUM_ATTRIBUTES = 1000
BBOX_COLUMNS: tuple[str, ...] = ("x_1", "y_1", "x_2", "y_2")
#: The In-Lab header, in order (the published set's ``info.csv``, and what ``cml-synth`` writes).
CSV_COLUMNS: list[str] = (
    ["image_name", *BBOX_COLUMNS, "evaluation_status", "category_label", "category_name", "category_type"]
    + [f"lm_{k}_{c}" for k in LANDMARK_KEYS for c in "xy"]
    + [f"lm_{k}_vis" for k in LANDMARK_KEYS]
    + [f"lm_{k}_in_pic" for k in LANDMARK_KEYS]
    + [f"attr_{i}" for i in range(NUM_ATTRIBUTES)]
)
#: The columns :func:`read_inlab` cannot do without.
REQUIRED = ["image_name", *BBOX_COLUMNS, "category_label"] + [
    f"lm_{k}_{c}" for k in LANDMARK_KEYS for c in ("x", "y", "vis")
]


def csv_row(
    image_name: str,
    bbox_px: Sequence[float],
    split: str,
    category: int,
    category_type: int,
    landmarks_px: np.ndarray,
    visible: np.ndarray,
    in_picture: np.ndarray,
    attributes: np.ndarray | None = None,
) -> list[str]:
    """One row of an In-Lab CSV, as strings in :data:`CSV_COLUMNS` order.

    Args:
        image_name: file name under ``images/``.
        bbox_px: ``(x1, y1, x2, y2)`` edge coordinates, written with one decimal.
        split: ``evaluation_status`` (``train``, ``val``, ``test``).
        category: 0-based DeepFashion-50 index or :data:`~cml.data.tables.NO_CATEGORY`; its name is looked up.
        category_type: 0 upper body, 1 lower body, 2 other.
        landmarks_px: (8, 2) ``(x, y)`` pixels in :data:`~cml.data.tables.LANDMARK_KEYS` order, two decimals
            (written as given: a writer that wants absent landmarks at 0, 0 zeroes them first).
        visible: (8,) 0/1.
        in_picture: (8,) 0/1.
        attributes: (NUM_ATTRIBUTES,) 0/1, or ``None`` for all 0.

    Raises:
        ValueError: for arrays of the wrong length.
    """
    px = np.asarray(landmarks_px, np.float64)
    vis, inpic = np.asarray(visible).reshape(-1), np.asarray(in_picture).reshape(-1)
    bbox = [float(b) for b in bbox_px]
    k = len(LANDMARK_KEYS)
    if px.shape != (k, 2) or vis.shape != (k,) or inpic.shape != (k,) or len(bbox) != 4:
        raise ValueError(
            f"csv_row: landmarks_px must be (8, 2), visible and in_picture (8,), bbox_px 4 numbers; got "
            f"{px.shape}, {vis.shape}, {inpic.shape}, {len(bbox)}"
        )
    if attributes is None:
        attrs = ["0.0"] * NUM_ATTRIBUTES
    else:
        attrs = [f"{float(a):.1f}" for a in np.asarray(attributes).reshape(-1)]
        if len(attrs) != NUM_ATTRIBUTES:
            raise ValueError(f"csv_row: attributes must have {NUM_ATTRIBUTES} entries, got {len(attrs)}")
    row = [str(image_name), *(f"{b:.1f}" for b in bbox), str(split), f"{float(category):.1f}"]
    row += [category_name(int(category)), f"{float(category_type):.1f}"]
    row += [f"{px[i, c]:.2f}" for i in range(k) for c in range(2)]
    row += [f"{float(v):.1f}" for v in vis] + [f"{float(v):.1f}" for v in inpic]
    return row + attrs


def write_inlab_csv(path: str | Path, rows: Iterable[Sequence[str]]) -> Path:
    """Write the :data:`CSV_COLUMNS` header and ``rows`` (from :func:`csv_row`) to ``path`` atomically (a
    temporary file beside it, then a rename): a reader never sees half a file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with tmp.open("w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(CSV_COLUMNS)
            for i, row in enumerate(rows):
                if len(row) != len(CSV_COLUMNS):
                    raise ValueError(f"{path}: row {i} has {len(row)} fields, the In-Lab header {len(CSV_COLUMNS)}")
                w.writerow(row)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return path


def read_inlab(
    csv_path: str | Path,
    *,
    left_right: LeftRight,
    split: str | None = None,
    report: ProblemReport | None = None,
    on_error: OnError = "raise",
) -> list[Annotation]:
    """Parse an In-Lab style ``info.csv``.

    Args:
        csv_path: the CSV file (or a folder holding ``info.csv``).
        left_right: ``"wearer"`` for the published In-Lab set (swap to our image-left convention), ``"image"`` for
            files already in our convention (``cml-synth`` output).
        split: keep only rows whose ``evaluation_status`` equals this.
        report: collects skipped rows and repairs.
        on_error: ``"raise"`` or ``"skip"`` (record in ``report``).

    Raises:
        DataError: naming the CSV and line for a missing column, unparsable value, NaN, unknown category, missing image.
    """
    path = Path(csv_path)
    if path.is_dir():
        path = path / "info.csv"
    if left_right not in ("wearer", "image"):
        raise UserError(f"left_right must be 'wearer' or 'image', got {left_right!r}")
    if not path.is_file():
        raise DataError(path, "annotation CSV not found")
    folder = path.parent
    image_dirs = [folder / "images", folder]
    out: list[Annotation] = []
    # a byte that is not UTF-8 spoils its row only (named with its line), not the whole file
    with path.open(newline="", encoding="utf-8", errors="surrogateescape") as f:
        reader = csv.DictReader(f)
        fields = reader.fieldnames or []
        missing = [c for c in REQUIRED if c not in fields]
        if missing:
            raise DataError(path, f"missing column(s) {missing[:6]}{'...' if len(missing) > 6 else ''}", 1)
        has_inpic = all(f"lm_{k}_in_pic" in fields for k in LANDMARK_KEYS)
        attr_cols = [c for c in fields if c.startswith("attr_")]
        for row in reader:
            line = reader.line_num
            try:
                _check_utf8(row, path, line)
                out_ann = _parse_row(row, path, line, image_dirs, has_inpic, attr_cols, left_right)
                if split is not None and out_ann.split != split:
                    continue
                out.append(check_annotation(out_ann, report))
            except DataError as e:
                raise_or_record(e, report, on_error)
    return out


def _check_utf8(row: dict[str, str | None], path: Path, line: int) -> None:
    """Raise a DataError naming the column of the first byte that did not decode as UTF-8."""
    for col, value in row.items():
        if not isinstance(value, str):
            continue
        bad = next((ch for ch in value if "\udc80" <= ch <= "\udcff"), None)
        if bad is not None:
            byte = ord(bad) - 0xDC00
            raise DataError(path, f"column {col}: byte 0x{byte:02x} is not UTF-8 text (save the CSV as UTF-8)", line)


def _parse_row(
    row: dict[str, str | None],
    path: Path,
    line: int,
    image_dirs: list[Path],
    has_inpic: bool,
    attr_cols: list[str],
    left_right: LeftRight,
) -> Annotation:
    def num(col: str) -> float:
        raw = row.get(col)
        if raw is None or raw == "":
            raise DataError(path, f"empty or missing value in column {col} (truncated row?)", line)
        try:
            v = float(raw)
        except ValueError as e:
            raise DataError(path, f"column {col}: not a number ({raw!r})", line) from e
        if math.isnan(v) or math.isinf(v):
            raise DataError(path, f"column {col}: value is {raw}", line)
        return v

    name = (row.get("image_name") or "").strip()
    if not name:
        raise DataError(path, "empty image_name", line)
    image_path = next((d / name for d in image_dirs if (d / name).is_file()), None)
    if image_path is None:
        raise DataError(path, f"image {name!r} not found in {image_dirs[0]} or {image_dirs[1]}", line)
    bbox = np.array([num("x_1"), num("y_1"), num("x_2"), num("y_2")], np.float32)
    label = num("category_label")
    if label != int(label):
        raise DataError(path, f"category_label must be a whole number, got {label}", line)
    category = int(label)
    cname = (row.get("category_name") or "").strip()
    if category != NO_CATEGORY and not 0 <= category < NUM_CATEGORIES:
        named_as = ""
        if cname:
            try:
                named_as = f"; category_name {cname!r} is category {category_index(cname)}"
            except KeyError:
                named_as = f"; category_name {cname!r} is not a category either"
        raise DataError(
            path,
            f"category_label {category} is not a category index (0..{NUM_CATEGORIES - 1} for DeepFashion's "
            f"{NUM_CATEGORIES} categories, -1 for none){named_as}",
            line,
        )
    if category != NO_CATEGORY and cname:
        try:
            named = category_index(cname)
        except KeyError as e:
            raise DataError(path, f"unknown category_name {cname!r}", line) from e
        if named != category:
            raise DataError(
                path,
                f"category_label {category} disagrees with category_name {cname!r} (that name is category {named}; "
                f"{category} is {category_name(category)!r})",
                line,
            )
    lms, vis, inpic = empty_landmarks()
    for i, k in enumerate(LANDMARK_KEYS):
        vis[i] = num(f"lm_{k}_vis") > 0
        inpic[i] = (num(f"lm_{k}_in_pic") > 0) if has_inpic else vis[i]
        x, y = row.get(f"lm_{k}_x"), row.get(f"lm_{k}_y")
        if inpic[i]:
            lms[i] = (num(f"lm_{k}_x"), num(f"lm_{k}_y"))
        elif x not in (None, "") and y not in (None, ""):
            # placeholder coordinates on absent landmarks are kept here and zeroed (and counted) by check_annotation
            try:
                lms[i] = (float(x), float(y))
            except ValueError:
                lms[i] = 0.0
            if not np.all(np.isfinite(lms[i])):
                lms[i] = 0.0
    if left_right == "wearer":
        flip = list(FLIP_INDICES)
        lms, vis, inpic = lms[flip], vis[flip], inpic[flip]
    attributes = None
    if attr_cols:
        attributes = np.array([int(num(c)) for c in attr_cols], np.int8)
    stem = Path(name).stem
    depth = image_dirs[0].parent / "depth" / f"{stem}.png"
    mask = image_dirs[0].parent / "masks" / f"{stem}.png"
    meta: dict[str, object] = {"left_right_source": left_right}
    if mask.is_file():
        meta["mask_path"] = str(mask)
    return Annotation(
        image_path=image_path,
        landmarks=lms,
        visible=vis,
        in_picture=inpic,
        bbox=bbox,
        category=category,
        attributes=attributes,
        depth_path=depth if depth.is_file() else None,
        source=f"{path}:{line}",
        split=(row.get("evaluation_status") or "").strip(),
        meta=meta,
    )
