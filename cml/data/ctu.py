"""Reader for the CTU Color and Depth Image Dataset of Spread Garments (``cloA*.yaml`` annotations).

Each annotation names its colour image (``path_c``, 1280×1024), its 16-bit depth image (``path_d``, 640×480 mm, not
registered to the colour image), the garment ``type``, ``shape`` (flat / wrinkled / folded), ``facing``, and a polygon
of named corners (``node_names`` + ``poly_c``, colour pixels). Fold lines appear as pairs of nodes named ``fold_k``.

Mapping of the named corners onto our 8 landmarks:

- collar: ``neckline-left/right`` if present, else ``collar-left/right``;
- sleeve: midpoint of the sleeve's two corners (``*-sleeve-inner`` and ``*-sleeve-outer``); a sleeve with only one
  corner annotated uses that corner;
- waistline: the top corners (``top-left/right``) of pants and skirts;
- hem: ``bottom-left/right`` for tops and skirts; for pants, the midpoint of each leg's two corners
  (``*-leg-outer``, ``*-leg-inner``).

Real files contain typos (``rigth``, ``sleave``, ``lef``); names are normalised before matching. CTU labels the
wearer's left like the In-Lab set; ``left_right="wearer"`` (the default, as published) swaps to our image-left.
Towels have no landmark slots and no DeepFashion category (``category = -1``); their CTU type is in ``meta``.
The category is the first DeepFashion category of the type's mapping; all of them are in ``meta["categories"]``
(evaluation counts a prediction right when it falls in that set).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import yaml

from cml.data.errors import DataError, OnError, ProblemReport, raise_or_record
from cml.data.inlab import LeftRight
from cml.data.schema import Annotation, check_annotation, empty_landmarks
from cml.data.tables import FLIP_INDICES, NO_CATEGORY, ctu_categories

_TYPOS = {"rigth": "right", "rihgt": "right", "lef": "left", "sleave": "sleeve", "sleve": "sleeve"}

#: landmark slot -> the node names whose mean gives it (first match wins among the alternatives).
_TOP_SLOTS: dict[int, list[list[str]]] = {
    0: [["neckline-left"], ["collar-left"]],
    1: [["neckline-right"], ["collar-right"]],
    2: [["left-sleeve-inner", "left-sleeve-outer"], ["left-sleeve-outer"], ["left-sleeve-inner"]],
    3: [["right-sleeve-inner", "right-sleeve-outer"], ["right-sleeve-outer"], ["right-sleeve-inner"]],
    6: [["bottom-left"]],
    7: [["bottom-right"]],
}
_PANTS_SLOTS: dict[int, list[list[str]]] = {
    4: [["top-left"]],
    5: [["top-right"]],
    6: [["left-leg-outer", "left-leg-inner"]],
    7: [["right-leg-outer", "right-leg-inner"]],
}
_SKIRT_SLOTS: dict[int, list[list[str]]] = {
    4: [["top-left"]],
    5: [["top-right"]],
    6: [["bottom-left"]],
    7: [["bottom-right"]],
}


def normalise_node_name(name: str) -> str:
    """Lower-case, hyphenated, with the typos of the real files fixed (``collar-rigth`` -> ``collar-right``)."""
    parts = re.split(r"[-_ ]+", name.strip().lower())
    return "-".join(_TYPOS.get(p, p) for p in parts if p)


def slots_for_type(ctu_type: str) -> dict[int, list[list[str]]]:
    base = ctu_type.split("-")[0]
    if base == "pants":
        return _PANTS_SLOTS
    if base == "skirt":
        return _SKIRT_SLOTS
    if base == "towel":
        return {}
    return _TOP_SLOTS


def read_ctu(
    yaml_path: str | Path, *, left_right: LeftRight = "wearer", report: ProblemReport | None = None
) -> Annotation:
    """Parse one CTU ``cloA*.yaml`` annotation.

    Returns:
        An :class:`~cml.data.schema.Annotation` with ``meta`` holding ``ctu_type``, ``shape``, ``facing``,
        ``categories`` (all DeepFashion indices of the type), ``polygon`` ([(name, x, y)] in file order, names
        normalised), ``fold_lines`` ([((x1, y1), (x2, y2))] colour pixels, by ``k``), ``moves`` and
        ``depth_registered = False``.

    Raises:
        DataError: naming the file for unreadable YAML, a missing key, a polygon/name count mismatch, non-finite
            coordinates or an unknown garment type.
    """
    path = Path(yaml_path)
    if not path.is_file():
        raise DataError(path, "annotation file not found")
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise DataError(path, f"not valid YAML ({e})") from e
    if not isinstance(doc, dict):
        raise DataError(path, "expected a YAML mapping at the top level")
    for key in ("type", "node_names", "poly_c", "path_c"):
        if key not in doc:
            raise DataError(path, f"missing key {key!r}")
    ctu_type = str(doc["type"]).strip().lower()
    try:
        cats = ctu_categories(ctu_type)
    except KeyError as e:
        raise DataError(path, str(e.args[0])) from e
    names = [normalise_node_name(n[0] if isinstance(n, list) else str(n)) for n in doc["node_names"]]
    try:
        poly = np.asarray(doc["poly_c"], dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise DataError(path, f"poly_c must be a list of [x, y] pairs ({e})") from e
    if poly.ndim != 2 or poly.shape[1] != 2:
        raise DataError(path, f"poly_c must be a list of [x, y] pairs, got shape {poly.shape}")
    if len(names) != len(poly):
        raise DataError(path, f"{len(names)} node_names but {len(poly)} poly_c points")
    if not np.all(np.isfinite(poly)):
        raise DataError(path, "poly_c holds a non-finite coordinate")

    corners: dict[str, np.ndarray] = {}
    folds: dict[int, list[np.ndarray]] = {}
    for name, pt in zip(names, poly, strict=True):
        m = re.fullmatch(r"fold-(\d+)", name)
        if m:
            folds.setdefault(int(m.group(1)), []).append(pt)
        else:
            corners.setdefault(name, pt)
    lms, vis, inpic = empty_landmarks()
    for slot, alternatives in slots_for_type(ctu_type).items():
        for names_needed in alternatives:
            if all(n in corners for n in names_needed):
                lms[slot] = np.mean([corners[n] for n in names_needed], axis=0)
                vis[slot] = inpic[slot] = 1
                break
    if left_right == "wearer":
        flip = list(FLIP_INDICES)
        lms, vis, inpic = lms[flip], vis[flip], inpic[flip]
    x1, y1 = poly.min(axis=0)
    x2, y2 = poly.max(axis=0)
    fold_lines = []
    for k in sorted(folds):
        pts = folds[k]
        if len(pts) != 2:
            raise DataError(path, f"fold_{k} has {len(pts)} points, expected a pair")
        fold_lines.append(((float(pts[0][0]), float(pts[0][1])), (float(pts[1][0]), float(pts[1][1]))))
    folder = path.parent
    depth_name = doc.get("path_d")
    depth_path = folder / str(depth_name) if depth_name else None
    if depth_path is not None and not depth_path.is_file():
        depth_path = None
        if report is not None:
            report.warn(str(path), "depth image named by path_d is missing: read without depth")
    ann = Annotation(
        image_path=folder / str(doc["path_c"]),
        landmarks=lms,
        visible=vis,
        in_picture=inpic,
        bbox=np.array([x1, y1, x2, y2], np.float32),
        category=cats[0] if cats else NO_CATEGORY,
        depth_path=depth_path,
        source=str(path),
        meta={
            "ctu_type": ctu_type,
            "categories": cats,
            "shape": str(doc.get("shape", "")),
            "facing": str(doc.get("facing", "")),
            "polygon": [(n, float(p[0]), float(p[1])) for n, p in zip(names, poly, strict=True)],
            "fold_lines": fold_lines,
            "moves": [list(map(float, mv)) for mv in (doc.get("moves") or [])],
            "depth_registered": False,
        },
    )
    return check_annotation(ann, report)


def read_ctu_folder(
    root: str | Path,
    *,
    left_right: LeftRight = "wearer",
    report: ProblemReport | None = None,
    on_error: OnError = "raise",
) -> list[Annotation]:
    """Read every ``cloA*.yaml`` under ``root`` (recursively), sorted by name."""
    out = []
    for p in sorted(Path(root).rglob("cloA*.yaml")):
        try:
            out.append(read_ctu(p, left_right=left_right, report=report))
        except DataError as e:
            raise_or_record(e, report, on_error)
    return out
