"""Garment templates: per category, the layout of the landmarks of the garment lying flat, and the rigid alignment
that makes comparing a garment with its template independent of where the garment lies.

A template file (``configs/manipulation/templates/<garment>.yaml``) names its category (a DeepFashion category name,
``none`` for the towel) and gives each relevant landmark's ``[x, y]`` in metres in a frame centred on the landmarks'
mean, the collar/waist towards ``+y``. ``cml-make-template`` writes one from an observation of a flat garment.
Plain numpy.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import yaml

from cml.data.tables import LANDMARK_NAMES, NUM_LANDMARKS

_SLOT = {name: i for i, name in enumerate(LANDMARK_NAMES)}


@dataclass(frozen=True)
class Template:
    """The flat layout of one category's landmarks.

    Attributes:
        category: DeepFashion category name (``none`` for a garment without one, e.g. a towel).
        garment: the garment type it was made from (informative).
        points_m: (8, 2) float64 landmark positions in the template frame, NaN rows for landmarks the category
            does not have.
        source: where the layout came from (free-form).
    """

    category: str
    garment: str
    points_m: np.ndarray
    source: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        p = np.asarray(self.points_m, np.float64)
        if p.shape != (NUM_LANDMARKS, 2):
            raise ValueError(f"template {self.category}: points_m must be ({NUM_LANDMARKS}, 2), got {p.shape}")
        if int(np.all(np.isfinite(p), axis=1).sum()) < 2:
            raise ValueError(f"template {self.category}: needs at least 2 landmarks")
        object.__setattr__(self, "points_m", p)

    @property
    def relevant(self) -> np.ndarray:
        """(8,) bool: the landmarks this template places."""
        return np.all(np.isfinite(self.points_m), axis=1)

    def to_yaml(self) -> str:
        pts = {LANDMARK_NAMES[k]: [round(float(x), 5) for x in self.points_m[k]] for k in np.flatnonzero(self.relevant)}
        body = {"category": self.category, "garment": self.garment, "landmarks_m": pts, "source": self.source}
        return yaml.safe_dump(body, sort_keys=False, default_flow_style=None)


def template_from_landmarks(
    category: str,
    garment: str,
    landmarks_xy_m: np.ndarray,
    present: np.ndarray,
    source: dict[str, object] | None = None,
) -> Template:
    """A template from observed table positions ``landmarks_xy_m (8, 2)`` of a flat garment lying collar up
    (``present (8,)`` marks the landmarks it has): centred on their mean."""
    xy = np.asarray(landmarks_xy_m, np.float64).reshape(NUM_LANDMARKS, -1)[:, :2]
    use = np.asarray(present, bool) & np.all(np.isfinite(xy), axis=1)
    pts = np.full((NUM_LANDMARKS, 2), np.nan)
    pts[use] = xy[use] - xy[use].mean(axis=0)
    return Template(category, garment, pts, dict(source or {}))


def read_template(path: str | Path) -> Template:
    """Read a template YAML file.

    Raises:
        ValueError: naming the file, for a missing key or an unknown landmark name.
    """
    p = Path(path)
    raw = yaml.safe_load(p.read_text())
    if not isinstance(raw, dict) or "category" not in raw or "landmarks_m" not in raw:
        raise ValueError(f"{p}: a template needs 'category' and 'landmarks_m'")
    pts = np.full((NUM_LANDMARKS, 2), np.nan)
    for name, xy in dict(raw["landmarks_m"]).items():
        if name not in _SLOT:
            raise ValueError(f"{p}: unknown landmark {name!r}; known: {', '.join(LANDMARK_NAMES)}")
        pts[_SLOT[name]] = np.asarray(xy, np.float64).reshape(2)
    return Template(str(raw["category"]), str(raw.get("garment", "")), pts, dict(raw.get("source") or {}))


def write_template(template: Template, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(template.to_yaml())
    return p


def default_template_dir() -> Path:
    """The shipped templates, ``cml.configs/manipulation/templates``."""
    return Path(str(resources.files("cml.configs").joinpath("manipulation", "templates")))


def load_templates(folder: str | Path | None = None) -> dict[str, Template]:
    """Every ``*.yaml`` template in ``folder`` (default: the shipped ones), keyed by category name.

    Raises:
        ValueError: when two files claim one category.
    """
    out: dict[str, Template] = {}
    for path in sorted(Path(folder or default_template_dir()).glob("*.yaml")):
        t = read_template(path)
        if t.category in out:
            raise ValueError(f"{path}: category {t.category!r} already has a template")
        out[t.category] = t
    return out


# ---------------------------------------------------------------------------------------------------- alignment
def fit_rigid(src_m: np.ndarray, dst_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotation ``R (2, 2)`` and translation ``t (2,)`` that best map ``src_m (N, 2)`` onto ``dst_m (N, 2)``
    in least squares (``dst ≈ src @ R.T + t``; 2-D Kabsch, no reflection, no scale). N >= 2.

    Raises:
        ValueError: for fewer than 2 pairs or non-finite points.
    """
    a, b = np.asarray(src_m, np.float64), np.asarray(dst_m, np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2 or len(a) < 2:
        raise ValueError(f"fit_rigid needs two (N, 2) point sets with N >= 2, got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("fit_rigid: points must be finite")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    angle = np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = np.cos(angle), np.sin(angle)
    r = np.array([[c, -s], [s, c]])
    return r, cb - r @ ca


def align_template(
    template: Template, observed_xy_m: np.ndarray, use: np.ndarray, robust: bool = False, inlier_m: float = 0.03
) -> np.ndarray:
    """The template moved rigidly onto the observed landmarks: :func:`fit_template`'s (8, 2) targets."""
    return fit_template(template, observed_xy_m, use, robust, inlier_m)[0]


def fit_template(
    template: Template,
    observed_xy_m: np.ndarray,
    use: np.ndarray,
    robust: bool = False,
    inlier_m: float = 0.03,
    prefer: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The template moved rigidly onto the observed landmarks, and the landmarks it was fitted to.

    Args:
        template: the category's template.
        observed_xy_m: (8, 2) (or (8, 3); ``z`` ignored) observed landmark positions on the table.
        use: (8,) bool, the observed landmarks to align to (only relevant, finite ones count; at least 2).
        robust: align to the largest set of landmarks that agree: every subset of 2 or more is fitted, the fit
            with the most landmarks within ``inlier_m`` of their targets wins (ties: the smaller sum of those
            distances), and it is refitted to those landmarks. Misplaced or misdetected landmarks then do not drag
            the targets of the ones in place.
        inlier_m: the agreement distance of ``robust``.
        prefer: (8,) bool, with ``robust``: among the fits with the most agreeing landmarks, one that agrees on
            exactly these wins before the sum of distances is compared (a caller passes the last fit's set, so
            that two equally good readings, e.g. a skirt folded at the waist fitted to its waist or to its hem,
            do not alternate from one step to the next).

    Returns:
        ``(aligned, fitted)``: (8, 2) where the template puts every landmark it has (NaN rows for the others), and
        (8,) bool, the landmarks the final fit was made to.

    Raises:
        ValueError: when fewer than 2 usable landmarks remain.
    """
    obs = np.asarray(observed_xy_m, np.float64).reshape(NUM_LANDMARKS, -1)[:, :2]
    sel = np.asarray(use, bool) & template.relevant & np.all(np.isfinite(obs), axis=1)
    if sel.sum() < 2:
        raise ValueError(f"align_template: {int(sel.sum())} usable landmarks, need 2")
    idx = np.flatnonzero(sel)
    src, dst = template.points_m[sel], obs[sel]
    r, t = fit_rigid(src, dst)
    fitted = sel.copy()
    if robust and len(src) >= 3:
        wanted = None if prefer is None else np.asarray(prefer, bool)[idx]
        best: tuple[int, int, float] = (-1, 0, -np.inf)
        for size in range(2, len(src) + 1):
            for subset in itertools.combinations(range(len(src)), size):
                rs, ts = fit_rigid(src[list(subset)], dst[list(subset)])
                res = np.linalg.norm(src @ rs.T + ts - dst, axis=1)
                inl = res <= inlier_m
                same = int(wanted is not None and np.array_equal(inl, wanted))
                key = (int(inl.sum()), same, -float(res[inl].sum()))
                if key > best and inl.sum() >= 2:
                    best = key
                    r, t = fit_rigid(src[inl], dst[inl])
                    fitted = np.zeros(NUM_LANDMARKS, bool)
                    fitted[idx[inl]] = True
    out = np.full((NUM_LANDMARKS, 2), np.nan)
    rel = template.relevant
    out[rel] = template.points_m[rel] @ r.T + t
    return out, fitted


def template_errors(template: Template, observed_xy_m: np.ndarray, use: np.ndarray | None = None) -> np.ndarray:
    """(8,) distance in metres of each observed landmark from the aligned template (aligned to ``use``, default
    every relevant landmark); NaN for landmarks the template does not have."""
    obs = np.asarray(observed_xy_m, np.float64).reshape(NUM_LANDMARKS, -1)[:, :2]
    sel = template.relevant if use is None else np.asarray(use, bool)
    aligned = align_template(template, obs, sel)
    return np.linalg.norm(obs - aligned, axis=1)
