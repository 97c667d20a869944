"""Readers for DeepFashion's *Category and Attribute Prediction* and *Fashion Landmark Detection* benchmarks.

Both use whitespace-separated text lists that start with a count line and a header line::

    289222
    image_name  clothes_type  landmark_visibility_1  landmark_location_x_1  landmark_location_y_1 ...
    img/Sheer_Pleated-Front_Blouse/img_00000001.jpg  1  0 146 102  0 173 095 ...

Layout expected under ``root``: ``Anno/list_category_cloth.txt``, ``Anno/list_category_img.txt``,
``Anno/list_bbox.txt``, ``Anno/list_landmarks.txt``, optional ``Anno/list_attr_img.txt``,
``Eval/list_eval_partition.txt`` and the images under ``root`` (paths in the lists are relative to it, e.g.
``img/...``). The Fashion Landmark Detection benchmark has the same layout without categories or attributes and with
an extra ``variation_type`` column in ``list_landmarks.txt``.

Landmark visibility flags: 0 visible, 1 occluded, 2 cut off (outside the picture). Upper-body garments have 6
landmarks (collar, sleeve, hem), lower-body 4 (waistline, hem), full-body 8; they fill our 8 slots through
:data:`~cml.data.tables.DEEPFASHION_LANDMARK_SLOTS`. DeepFashion's left/right is the image's, as in our schema.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from cml.data.errors import DataError, OnError, ProblemReport, raise_or_record
from cml.data.schema import Annotation, check_annotation, empty_landmarks
from cml.data.tables import CATEGORY_NAMES, DEEPFASHION_LANDMARK_SLOTS

NUM_ATTRIBUTES = 1000


def iter_list_file(path: Path, expect_header: str | None = None) -> Iterator[tuple[int, list[str]]]:
    """Yield ``(line_number, fields)`` for the data lines of a DeepFashion list file.

    Checks the count line and, when given, that the header starts with ``expect_header``.

    Raises:
        DataError: missing file, missing/invalid count line, wrong header, or a count that does not match the lines.
    """
    if not path.is_file():
        raise DataError(path, "annotation file not found")
    with path.open("r", encoding="utf-8", errors="strict") as f:
        try:
            lines = f.read().splitlines()
        except UnicodeDecodeError as e:
            raise DataError(path, f"not a text file ({e})") from e
    if len(lines) < 2:
        raise DataError(path, "expected a count line and a header line", 1)
    try:
        count = int(lines[0].strip())
    except ValueError as e:
        raise DataError(path, f"first line must be the number of entries, got {lines[0]!r}", 1) from e
    header = lines[1].split()
    if expect_header is not None and (not header or header[0] != expect_header):
        raise DataError(path, f"second line must be the header starting with {expect_header!r}", 2)
    n = 0
    for i, raw in enumerate(lines[2:], start=3):
        fields = raw.split()
        if not fields:
            continue
        n += 1
        yield i, fields
    if n != count:
        raise DataError(path, f"count line says {count} entries but the file has {n} (truncated file?)", 1)


def read_category_cloth(path: Path) -> list[tuple[str, int]]:
    """``list_category_cloth.txt`` -> [(name, clothes type 1/2/3)] in file order; checks the names match ours."""
    out = []
    for line, f in iter_list_file(path, "category_name"):
        if len(f) != 2:
            raise DataError(path, f"expected 'name type', got {len(f)} fields", line)
        out.append((f[0], _int(f[1], path, line, "clothes type")))
    names = tuple(n for n, _ in out)
    if names != CATEGORY_NAMES[: len(names)]:
        raise DataError(path, "category names differ from the DeepFashion-50 table in cml.data.tables")
    return out


def read_landmark_list(
    path: Path, *, has_variation: bool, report: ProblemReport | None = None, on_error: OnError = "raise"
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, int, str]]:
    """Parse ``list_landmarks.txt``.

    Returns:
        image name -> (landmarks (8, 2) float32, visible (8,), in_picture (8,), clothes_type, source ``file:line``).
    """
    header = "image_name"
    out: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, int, str]] = {}
    lead = 3 if has_variation else 2
    for line, f in iter_list_file(path, header):
        try:
            if len(f) < lead:
                raise DataError(path, f"truncated line ({len(f)} fields)", line)
            ctype = _int(f[1], path, line, "clothes_type")
            if ctype not in DEEPFASHION_LANDMARK_SLOTS:
                raise DataError(path, f"clothes_type must be 1, 2 or 3, got {ctype}", line)
            slots = DEEPFASHION_LANDMARK_SLOTS[ctype]
            vals = f[lead:]
            # Lines may carry trailing zero triples up to 8 landmarks; the first len(slots) are the garment's.
            if len(vals) < 3 * len(slots) or len(vals) % 3:
                raise DataError(
                    path, f"clothes_type {ctype} needs {len(slots)} landmark triples, got {len(vals)} values", line
                )
            lms, vis, inpic = empty_landmarks()
            for j, slot in enumerate(slots):
                flag = _int(vals[3 * j], path, line, "visibility")
                if flag not in (0, 1, 2):
                    raise DataError(path, f"landmark visibility must be 0, 1 or 2, got {flag}", line)
                lms[slot] = (_float(vals[3 * j + 1], path, line), _float(vals[3 * j + 2], path, line))
                vis[slot] = flag == 0
                inpic[slot] = flag != 2
            out[f[0]] = (lms, vis, inpic, ctype, f"{path}:{line}")
        except DataError as e:
            raise_or_record(e, report, on_error)
    return out


def read_deepfashion(
    root: str | Path,
    *,
    split: str | None = None,
    benchmark: str = "category",
    with_attributes: bool = True,
    report: ProblemReport | None = None,
    on_error: OnError = "raise",
) -> list[Annotation]:
    """Read a DeepFashion benchmark folder into :class:`~cml.data.schema.Annotation` records.

    Args:
        root: the benchmark folder (holding ``Anno/``, ``Eval/`` and the images).
        split: keep only ``train`` / ``val`` / ``test`` entries of ``Eval/list_eval_partition.txt``; None keeps all.
        benchmark: ``"category"`` (Category and Attribute Prediction) or ``"fld"`` (Fashion Landmark Detection:
            no categories, extra ``variation_type`` column).
        with_attributes: read ``Anno/list_attr_img.txt`` when present (category benchmark only).
        report: collects skipped lines and repairs.
        on_error: ``"raise"`` stops at the first bad line with a :class:`DataError` naming file and line;
            ``"skip"`` drops the line and records it in ``report``.
    """
    root = Path(root)
    anno = root / "Anno"
    if benchmark not in ("category", "fld"):
        raise ValueError(f"benchmark must be 'category' or 'fld', got {benchmark!r}")
    fld = benchmark == "fld"
    landmarks = read_landmark_list(anno / "list_landmarks.txt", has_variation=fld, report=report, on_error=on_error)
    bboxes = _read_table(anno / "list_bbox.txt", 4, float, report, on_error)
    partition = _read_partition(root / "Eval" / "list_eval_partition.txt", report, on_error)
    categories: dict[str, tuple[int, str]] = {}
    attributes: dict[str, tuple[np.ndarray, str]] = {}
    if not fld:
        read_category_cloth(anno / "list_category_cloth.txt")
        for name, (vals, src) in _read_table(anno / "list_category_img.txt", 1, int, report, on_error).items():
            label = int(vals[0])
            if not 1 <= label <= len(CATEGORY_NAMES):
                raise_or_record(DataError.at(src, f"category label {label} outside 1..50"), report, on_error)
                continue
            categories[name] = (label - 1, src)
        attr_path = anno / "list_attr_img.txt"
        if with_attributes and attr_path.is_file():
            for name, (vals, src) in _read_table(attr_path, NUM_ATTRIBUTES, int, report, on_error).items():
                arr = np.asarray(vals, np.int8)
                if not np.isin(arr, (-1, 0, 1)).all():
                    raise_or_record(DataError.at(src, "attribute labels must be -1, 0 or 1"), report, on_error)
                    continue
                attributes[name] = (arr, src)

    out: list[Annotation] = []
    for name, (lms, vis, inpic, ctype, src) in landmarks.items():
        part = partition.get(name, "")
        if split is not None and part != split:
            continue
        try:
            if name not in bboxes:
                raise DataError.at(src, f"{name} has landmarks but no entry in list_bbox.txt")
            category = -1
            if not fld:
                if name not in categories:
                    raise DataError.at(src, f"{name} has no entry in list_category_img.txt")
                category = categories[name][0]
            ann = Annotation(
                image_path=root / name,
                landmarks=lms,
                visible=vis,
                in_picture=inpic,
                bbox=np.asarray(bboxes[name][0], np.float32),
                category=category,
                attributes=attributes[name][0] if name in attributes else None,
                source=src,
                split=part,
                meta={"clothes_type": ctype},
            )
            out.append(check_annotation(ann, report))
        except DataError as e:
            raise_or_record(e, report, on_error)
    return out


def _read_table(
    path: Path, n_values: int, kind: type, report: ProblemReport | None, on_error: OnError
) -> dict[str, tuple[list, str]]:
    out: dict[str, tuple[list, str]] = {}
    for line, f in iter_list_file(path, "image_name"):
        try:
            if len(f) != 1 + n_values:
                raise DataError(path, f"expected {1 + n_values} fields, got {len(f)} (truncated line?)", line)
            conv = _int if kind is int else _float
            out[f[0]] = ([conv(v, path, line) for v in f[1:]], f"{path}:{line}")
        except DataError as e:
            raise_or_record(e, report, on_error)
    return out


def _read_partition(path: Path, report: ProblemReport | None, on_error: OnError) -> dict[str, str]:
    out: dict[str, str] = {}
    if not path.is_file():
        return out
    for line, f in iter_list_file(path, "image_name"):
        if len(f) != 2 or f[1] not in ("train", "val", "test"):
            err = DataError(path, f"expected 'image_name train|val|test', got {' '.join(f)!r}", line)
            raise_or_record(err, report, on_error)
            continue
        out[f[0]] = f[1]
    return out




def _int(s: str, path: Path, line: int, what: str = "value") -> int:
    try:
        return int(s)
    except ValueError as e:
        raise DataError(path, f"{what} must be an integer, got {s!r}", line) from e


def _float(s: str, path: Path, line: int, what: str = "coordinate") -> float:
    try:
        v = float(s)
    except ValueError as e:
        raise DataError(path, f"{what} must be a number, got {s!r}", line) from e
    if not np.isfinite(v):
        raise DataError(path, f"{what} is not finite ({s})", line)
    return v
