"""One entry point over every reader: ``read_dataset(root, format=...)`` with format detection."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from cml.data.ctu import read_ctu_folder
from cml.data.deepfashion import read_deepfashion
from cml.data.errors import DataError, OnError, ProblemReport
from cml.data.inlab import LeftRight, read_inlab
from cml.data.schema import Annotation
from cml.errors import UserError

Format = Literal["auto", "deepfashion", "fld", "inlab", "ctu"]
FORMATS = ("deepfashion", "fld", "inlab", "ctu")


def detect_format(root: str | Path) -> str:
    """Guess a dataset folder's format from its files.

    Raises:
        DataError: when no known layout is found.
    """
    root = Path(root)
    if root.is_file() and root.suffix == ".csv":
        return "inlab"
    if not root.is_dir():
        raise DataError(root, "dataset folder not found")
    lm = root / "Anno" / "list_landmarks.txt"
    if lm.is_file():
        with lm.open() as f:
            f.readline()
            header = f.readline().split()
        return "fld" if "variation_type" in header else "deepfashion"
    if (root / "info.csv").is_file():
        return "inlab"
    if any(root.rglob("cloA*.yaml")):
        return "ctu"
    raise DataError(
        root, "unknown dataset layout: expected Anno/list_landmarks.txt (DeepFashion), info.csv (In-Lab) or cloA*.yaml"
    )


def read_dataset(
    root: str | Path,
    *,
    format: Format = "auto",
    split: str | None = None,
    left_right: LeftRight | None = None,
    report: ProblemReport | None = None,
    on_error: OnError = "raise",
) -> list[Annotation]:
    """Read any supported dataset into annotation records.

    Args:
        root: dataset folder (or an In-Lab CSV file).
        format: one of :data:`FORMATS` or ``"auto"``.
        split: keep one split (DeepFashion partition / In-Lab ``evaluation_status``); CTU has none.
        left_right: In-Lab and CTU only: ``"wearer"`` (as published) or ``"image"`` (``cml-synth`` output).
            Defaults to ``"wearer"`` for CTU; must be given for In-Lab unless the folder's ``manifest.json``
            states it (``cml-synth`` writes ``"left_right": "image"``).
        report: collects skipped samples and repairs.
        on_error: ``"raise"`` or ``"skip"``.
    """
    fmt = detect_format(root) if format == "auto" else format
    if fmt in ("deepfashion", "fld"):
        return read_deepfashion(
            root, split=split, benchmark="fld" if fmt == "fld" else "category", report=report, on_error=on_error
        )
    if fmt == "inlab":
        lr = left_right or _manifest_left_right(Path(root))
        if lr is None:
            raise UserError(
                f"{root}: say which left/right convention this In-Lab CSV uses: 'wearer' (the published In-Lab set) "
                "or 'image' (cml-synth output): cml-data check --left-right wearer, data.left_right=wearer for "
                "cml-train / cml-eval, or \"left_right\" in a manifest.json beside the CSV"
            )
        return read_inlab(root, left_right=lr, split=split, report=report, on_error=on_error)
    if fmt == "ctu":
        return read_ctu_folder(root, left_right=left_right or "wearer", report=report, on_error=on_error)
    raise UserError(f"unknown format {fmt!r}; expected one of {FORMATS} or 'auto'")


def _manifest_left_right(root: Path) -> LeftRight | None:
    import json

    folder = root if root.is_dir() else root.parent
    manifest = folder / "manifest.json"
    if not manifest.is_file():
        return None
    value = json.loads(manifest.read_text()).get("left_right")
    if value in ("wearer", "image"):
        return value  # type: ignore[no-any-return]
    return None
