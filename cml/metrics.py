"""Evaluation metrics shared by training, the classic baselines and the robot evaluations.

Landmark normalized error, category top-k, attribute recall@k, cross-dataset top-k, the confusion matrix; mask
IoU; Wilson intervals of proportions and percentile-bootstrap intervals of medians.

Every function here is pure numpy: it takes the masks in its signature, returns new arrays and never writes into
its inputs (the tests pass read-only arrays to hold that). Shapes use ``N`` samples, ``K`` landmarks (8, in
:data:`cml.data.tables.LANDMARK_NAMES` order), ``C`` categories and ``A`` attributes; sizes are written ``(w, h)``.

Ranking rule shared by the top-k metrics: classes are ranked by descending score and ties go to the lower class
index (what a stable descending sort gives), so a result never depends on the sort implementation.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from cml.data.tables import CTU_TO_DEEPFASHION, FLIP_INDICES, NO_CATEGORY, ctu_categories

__all__ = [
    "CrossTopkResult",
    "NEResult",
    "attribute_recall_at_k",
    "bootstrap_median_interval",
    "confusion_matrix",
    "cross_dataset_topk",
    "ctu_allowed_categories",
    "ctu_target_sets",
    "iou",
    "mask_logits_to_targets",
    "mean_over_landmarks",
    "normalized_error",
    "topk_accuracy",
    "wilson_interval",
]


@dataclass(frozen=True)
class NEResult:
    """Normalized error of a set of landmark predictions.

    Attributes:
        per_landmark: (K,) float64 mean NE of each landmark over the samples where it is visible; NaN for a
            landmark that is visible in no sample.
        average: mean of the non-NaN entries of ``per_landmark`` (the papers' "Avg." column: every landmark
            weighs the same, however often it is visible); NaN when no landmark is visible anywhere.
        per_sample: (N,) float64 mean NE over each sample's visible landmarks; NaN for a sample with none.
        distances: (N, K) float64 NE of every visible landmark (after the swap rule); NaN where not visible.
        counts: (K,) int64 number of samples in which each landmark is visible.
        swapped: (N,) bool, True where the left/right-swapped prediction was kept (always False without the rule).
    """

    per_landmark: np.ndarray
    average: float
    per_sample: np.ndarray
    distances: np.ndarray
    counts: np.ndarray
    swapped: np.ndarray

    @property
    def num_samples(self) -> int:
        """N, every sample passed in (including those without a visible landmark)."""
        return int(self.per_sample.shape[0])

    @property
    def num_swapped(self) -> int:
        """How many samples kept their left/right-swapped prediction."""
        return int(self.swapped.sum())


@dataclass(frozen=True)
class CrossTopkResult:
    """Top-k accuracy of DeepFashion predictions against another dataset's classes.

    Attributes:
        accuracy: ``{k: fraction}`` over the evaluated samples; NaN when no sample was evaluated.
        num_evaluated: samples whose target set is non-empty.
        num_excluded: samples whose target set is empty (e.g. CTU towels) and which were left out.
    """

    accuracy: dict[int, float]
    num_evaluated: int
    num_excluded: int


def mean_over_landmarks(per_landmark: Sequence[float] | np.ndarray) -> float:
    """(K,) per-landmark values -> their mean over the finite entries; NaN when none is finite.

    This is the papers' "Avg." column, used by :func:`normalized_error` and by the report tables.
    """
    values = np.asarray(per_landmark, dtype=np.float64)
    finite = np.isfinite(values)
    return float(values[finite].mean()) if finite.any() else float("nan")


def _masked_row_mean(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(N, K) values, (N, K) bool mask -> (N,) mean over the masked entries of each row, NaN for an empty row."""
    counts = mask.sum(axis=1)
    sums = np.where(mask, values, 0.0).sum(axis=1)
    return np.divide(sums, counts, out=np.full(counts.shape, np.nan), where=counts > 0)


def normalized_error(
    pred: np.ndarray,
    true: np.ndarray,
    visible: np.ndarray,
    image_size: np.ndarray | Sequence[float],
    *,
    swap_if_better: bool = False,
    flip_indices: Sequence[int] = FLIP_INDICES,
) -> NEResult:
    """Normalized error (NE) of landmark predictions, as in the DeepFashion / CTU / In-Lab papers.

    ``pred (N, K, 2)``, ``true (N, K, 2)`` pixel ``(x, y)``, ``visible (N, K)``, ``image_size (N, 2)`` or ``(2,)``
    as ``(w, h)`` of the (cropped) image the coordinates live in.

    The NE of one landmark is the L2 distance between prediction and truth after dividing x by w and y by h, so
    coordinates lie in [0, 1]. Only visible landmarks count. ``per_landmark[k]`` averages landmark k over the
    samples where it is visible and ``average`` is the mean of the per-landmark values (see :class:`NEResult`).

    Swap-if-better (CTU and In-Lab evaluation): for every sample, the prediction is also scored with its left and
    right landmarks exchanged (``pred[:, flip_indices]``), and the version with the lower mean NE over that
    sample's visible landmarks is kept. A tie keeps the original; a swapped version that puts a non-finite
    coordinate on a visible landmark is never kept.

    Args:
        pred: (N, K, 2) predicted pixel coordinates; must be finite at visible landmarks.
        true: (N, K, 2) ground-truth pixel coordinates; must be finite at visible landmarks (others are ignored).
        visible: (N, K) mask, non-zero where the ground-truth landmark is visible.
        image_size: (N, 2) per-sample or (2,) shared ``(w, h)`` in pixels, all > 0.
        swap_if_better: apply the swap-if-better rule.
        flip_indices: (K,) permutation, ``flip_indices[k]`` is the slot landmark k moves to under a mirror.

    Returns:
        The :class:`NEResult`.

    Raises:
        ValueError: naming the argument, for a wrong shape, a non-positive size, a non-finite visible coordinate
            or a ``flip_indices`` that is not a permutation of ``range(K)``.
    """
    pred_arr = np.asarray(pred, dtype=np.float64)
    true_arr = np.asarray(true, dtype=np.float64)
    vis = np.asarray(visible) != 0
    if pred_arr.ndim != 3 or pred_arr.shape[2] != 2:
        raise ValueError(f"normalized_error: pred must be (N, K, 2), got {pred_arr.shape}")
    n, k, _ = pred_arr.shape
    if true_arr.shape != pred_arr.shape:
        raise ValueError(f"normalized_error: true must have pred's shape {pred_arr.shape}, got {true_arr.shape}")
    if vis.shape != (n, k):
        raise ValueError(f"normalized_error: visible must be (N, K) = {(n, k)}, got {vis.shape}")
    size = np.asarray(image_size, dtype=np.float64)
    if size.shape == (2,):
        size = np.broadcast_to(size, (n, 2))
    if size.shape != (n, 2):
        raise ValueError(f"normalized_error: image_size must be (2,) or (N, 2) = {(n, 2)} as (w, h), got {size.shape}")
    if not (np.all(np.isfinite(size)) and np.all(size > 0)):
        raise ValueError("normalized_error: image_size must be finite and > 0 (w, h) pixels")
    flip = np.asarray(flip_indices, dtype=np.int64)
    if flip.shape != (k,) or not np.array_equal(np.sort(flip), np.arange(k)):
        raise ValueError(f"normalized_error: flip_indices must be a permutation of range({k}), got {flip.tolist()}")
    for name, arr in (("pred", pred_arr), ("true", true_arr)):
        bad = vis & ~np.all(np.isfinite(arr), axis=2)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise ValueError(
                f"normalized_error: {name} has {int(bad.sum())} non-finite coordinate(s) at visible landmarks "
                f"(first: sample {i}, landmark {j})"
            )

    scale = size[:, None, :]
    dist = np.where(vis, np.linalg.norm((pred_arr - true_arr) / scale, axis=2), np.nan)
    swapped = np.zeros(n, dtype=bool)
    if swap_if_better and n > 0:
        dist_swapped = np.where(vis, np.linalg.norm((pred_arr[:, flip] - true_arr) / scale, axis=2), np.nan)
        # A NaN mean (non-finite swapped coordinate, or no visible landmark) compares False: keep the original.
        swapped = _masked_row_mean(dist_swapped, vis) < _masked_row_mean(dist, vis)
        dist = np.where(swapped[:, None], dist_swapped, dist)

    counts = vis.sum(axis=0).astype(np.int64)
    sums = np.where(vis, dist, 0.0).sum(axis=0)
    per_landmark = np.divide(sums, counts, out=np.full(k, np.nan), where=counts > 0)
    return NEResult(
        per_landmark=per_landmark,
        average=mean_over_landmarks(per_landmark),
        per_sample=_masked_row_mean(dist, vis),
        distances=dist,
        counts=counts,
        swapped=swapped,
    )


def _check_scores(where: str, name: str, scores: np.ndarray) -> np.ndarray:
    arr = np.asarray(scores)
    if arr.ndim != 2:
        raise ValueError(f"{where}: {name} must be 2-D (N, C), got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"{where}: {name} must be real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if np.isnan(arr).any():
        raise ValueError(f"{where}: {name} contains NaN")
    return arr


def _check_ks(where: str, ks: Iterable[int], num_classes: int) -> tuple[int, ...]:
    out = tuple(int(k) for k in ks)
    for k in out:
        if not 1 <= k <= num_classes:
            raise ValueError(f"{where}: k={k} outside 1..{num_classes} (the number of classes)")
    return out


def _topk_indices(scores: np.ndarray, k: int) -> np.ndarray:
    """(N, C) scores -> (N, k) indices of the k highest, ties to the lower index (a stable descending sort)."""
    return np.argsort(-scores, axis=1, kind="stable")[:, :k]


def topk_accuracy(
    logits: np.ndarray,
    target: np.ndarray,
    ks: Sequence[int] = (1, 3, 5),
    *,
    valid_mask: np.ndarray | None = None,
) -> dict[int, float]:
    """Category top-k accuracy. ``logits (N, C)``, ``target (N,)`` int in ``0..C-1`` or -1.

    A sample is right at k when its target is among its k highest logits (ties to the lower class index, so a
    tie never counts as a hit for free). Samples whose target is -1 (:data:`~cml.data.tables.NO_CATEGORY`) or
    whose ``valid_mask`` entry is False are left out.

    Args:
        logits: (N, C) scores (logits or probabilities; only their order matters). No NaN.
        target: (N,) int class indices, -1 to ignore.
        ks: the k values, each in ``1..C``.
        valid_mask: optional (N,) bool, False to leave a sample out.

    Returns:
        ``{k: fraction of the counted samples}``; NaN for every k when no sample is counted.

    Raises:
        ValueError: for mismatched shapes, NaN logits, a target outside ``-1..C-1`` or a k outside ``1..C``.
    """
    where = "topk_accuracy"
    scores = _check_scores(where, "logits", logits)
    n, c = scores.shape
    tgt = np.asarray(target)
    if tgt.shape != (n,) or not np.issubdtype(tgt.dtype, np.integer):
        raise ValueError(f"{where}: target must be (N,) = ({n},) integers, got {tgt.shape} {tgt.dtype}")
    if np.any((tgt < NO_CATEGORY) | (tgt >= c)):
        raise ValueError(f"{where}: target values must be -1 (ignored) or in 0..{c - 1}, got {np.unique(tgt)}")
    keep = tgt != NO_CATEGORY
    if valid_mask is not None:
        mask = np.asarray(valid_mask, dtype=bool)
        if mask.shape != (n,):
            raise ValueError(f"{where}: valid_mask must be (N,) = ({n},), got {mask.shape}")
        keep &= mask
    ks_checked = _check_ks(where, ks, c)
    if not keep.any():
        return {k: float("nan") for k in ks_checked}
    s, t = scores[keep], tgt[keep]
    own = s[np.arange(len(t)), t][:, None]
    lower = np.arange(c)[None, :] < t[:, None]
    rank = (s > own).sum(axis=1) + ((s == own) & lower).sum(axis=1)  # 0 = best; same order as _topk_indices
    return {k: float(np.mean(rank < k)) for k in ks_checked}


def attribute_recall_at_k(scores: np.ndarray, target: np.ndarray, ks: Sequence[int] = (3, 5)) -> dict[int, float]:
    """DeepFashion attribute recall@k. ``scores (N, A)``, ``target (N, A)`` in {0, 1}.

    For every image the k highest-scoring attributes are its predictions (ties to the lower attribute index).
    For every attribute a, recall_a = (images where a is positive and among that image's top k) / (images where
    a is positive). The result is the mean of recall_a over the attributes that are positive in at least one
    image (a macro average: a rare attribute weighs as much as a common one). DeepFashion's ``-1`` (absent) must
    be mapped to 0 by the caller.

    Args:
        scores: (N, A) attribute scores. No NaN.
        target: (N, A) ground truth, 1 where the attribute is present, else 0.
        ks: the k values, each in ``1..A``.

    Returns:
        ``{k: mean recall}``; NaN for every k when no attribute is positive anywhere.

    Raises:
        ValueError: for mismatched shapes, NaN scores, target values outside {0, 1} or a k outside ``1..A``.
    """
    where = "attribute_recall_at_k"
    s = _check_scores(where, "scores", scores)
    n, a = s.shape
    tgt = np.asarray(target)
    if tgt.shape != (n, a):
        raise ValueError(f"{where}: target must have scores' shape {(n, a)}, got {tgt.shape}")
    if not np.all((tgt == 0) | (tgt == 1)):
        raise ValueError(f"{where}: target must be 0/1 (map DeepFashion's -1 to 0 first), got {np.unique(tgt)}")
    positive = tgt == 1
    ks_checked = _check_ks(where, ks, a)
    num_pos = positive.sum(axis=0)
    has_pos = num_pos > 0
    out: dict[int, float] = {}
    order = np.argsort(-s, axis=1, kind="stable")
    for k in ks_checked:
        in_topk = np.zeros((n, a), dtype=bool)
        np.put_along_axis(in_topk, order[:, :k], True, axis=1)
        hits = (in_topk & positive).sum(axis=0)
        out[k] = float(np.mean(hits[has_pos] / num_pos[has_pos])) if has_pos.any() else float("nan")
    return out


def mask_logits_to_targets(logits: np.ndarray, allowed: Sequence[int]) -> np.ndarray:
    """``logits (N, C)`` -> a new (N, C) float array with ``-inf`` outside the ``allowed`` class indices.

    Used to restrict a DeepFashion classifier to the categories that another dataset's classes can map to.

    Raises:
        ValueError: for an empty ``allowed`` or an index outside ``0..C-1``.
    """
    scores = _check_scores("mask_logits_to_targets", "logits", logits)
    c = scores.shape[1]
    idx = np.asarray(list(allowed), dtype=np.int64)
    if idx.size == 0:
        raise ValueError("mask_logits_to_targets: allowed is empty; at least one class must stay")
    if np.any((idx < 0) | (idx >= c)):
        bad = sorted({int(i) for i in idx if not 0 <= i < c})
        raise ValueError(f"mask_logits_to_targets: allowed indices must be in 0..{c - 1}, got {bad}")
    keep = np.zeros(c, dtype=bool)
    keep[idx] = True
    return np.where(keep[None, :], scores, -np.inf)


def cross_dataset_topk(
    logits: np.ndarray,
    target_sets: Sequence[tuple[int, ...]],
    ks: Sequence[int] = (1, 3, 5),
    *,
    allowed: Sequence[int] | None = None,
) -> CrossTopkResult:
    """Top-k accuracy of DeepFashion logits on a dataset whose classes map to sets of DeepFashion categories.

    ``logits (N, C)``; ``target_sets[i]`` holds the DeepFashion indices sample i's class may be (e.g. CTU
    ``pants`` -> Jeans, Jeggings, Joggers, Leggings; see :func:`ctu_target_sets`). The logits are first masked
    to ``allowed`` (:func:`mask_logits_to_targets`); a sample is right at k when any of its k highest masked
    logits is in its target set. Samples with an empty set (CTU ``towel``) are excluded and counted.

    Args:
        logits: (N, C) scores. No NaN.
        target_sets: N tuples of class indices.
        ks: the k values, each in ``1..C``.
        allowed: the classes the target dataset can map to; default the union of the non-empty ``target_sets``
            (pass :func:`ctu_allowed_categories` for the full CTU set, or ``range(C)`` for no masking).

    Returns:
        The :class:`CrossTopkResult`.

    Raises:
        ValueError: for a length mismatch, an index outside ``0..C-1``, or a target class outside ``allowed``.
    """
    where = "cross_dataset_topk"
    scores = _check_scores(where, "logits", logits)
    n, c = scores.shape
    if len(target_sets) != n:
        raise ValueError(f"{where}: target_sets has {len(target_sets)} entries for {n} rows of logits")
    member = np.zeros((n, c), dtype=bool)
    for i, classes in enumerate(target_sets):
        idx = np.asarray(list(classes), dtype=np.int64)
        if np.any((idx < 0) | (idx >= c)):
            raise ValueError(f"{where}: target_sets[{i}] = {tuple(classes)} has an index outside 0..{c - 1}")
        member[i, idx] = True
    evaluated = member.any(axis=1)
    ks_checked = _check_ks(where, ks, c)
    num_excluded = int(n - evaluated.sum())
    if not evaluated.any():
        return CrossTopkResult({k: float("nan") for k in ks_checked}, 0, num_excluded)
    allowed_idx = np.flatnonzero(member.any(axis=0)) if allowed is None else np.asarray(list(allowed), np.int64)
    masked = mask_logits_to_targets(scores[evaluated], allowed_idx.tolist())
    outside = member[evaluated] & np.isneginf(masked) & ~np.isneginf(scores[evaluated])
    if outside.any():
        bad = sorted({int(j) for j in np.nonzero(outside)[1]})
        raise ValueError(f"{where}: target classes {bad} are not in allowed")
    member_eval = member[evaluated]
    order = _topk_indices(masked, max(ks_checked))
    hit_at = np.take_along_axis(member_eval, order, axis=1)  # (M, kmax): is the j-th prediction in the set
    accuracy = {k: float(np.mean(hit_at[:, :k].any(axis=1))) for k in ks_checked}
    return CrossTopkResult(accuracy, int(evaluated.sum()), num_excluded)


def ctu_target_sets(ctu_types: Sequence[str]) -> list[tuple[int, ...]]:
    """CTU garment type names (N,) -> their DeepFashion target sets, for :func:`cross_dataset_topk`."""
    return [ctu_categories(t) for t in ctu_types]


def ctu_allowed_categories() -> tuple[int, ...]:
    """Every DeepFashion index that some CTU garment type maps to (sorted)."""
    return tuple(sorted({i for t in CTU_TO_DEEPFASHION for i in ctu_categories(t)}))


def confusion_matrix(pred: np.ndarray, true: np.ndarray, num_classes: int) -> np.ndarray:
    """``pred (N,)``, ``true (N,)`` int -> (C, C) int64 counts, rows = true class, columns = predicted class.

    Samples whose true class is -1 (:data:`~cml.data.tables.NO_CATEGORY`) are skipped, as in
    :func:`topk_accuracy`.

    Raises:
        ValueError: for mismatched shapes, non-integers, or a value outside ``0..C-1`` (``-1..C-1`` for ``true``).
    """
    p, t = np.asarray(pred), np.asarray(true)
    if p.ndim != 1 or t.shape != p.shape:
        raise ValueError(f"confusion_matrix: pred and true must be (N,) of equal length, got {p.shape}, {t.shape}")
    if p.size and not (np.issubdtype(p.dtype, np.integer) and np.issubdtype(t.dtype, np.integer)):
        raise ValueError(f"confusion_matrix: pred and true must be integers, got {p.dtype}, {t.dtype}")
    if num_classes < 1:
        raise ValueError(f"confusion_matrix: num_classes must be >= 1, got {num_classes}")
    keep = t != NO_CATEGORY
    p, t = p[keep].astype(np.int64), t[keep].astype(np.int64)
    for name, arr in (("pred", p), ("true", t)):
        if np.any((arr < 0) | (arr >= num_classes)):
            raise ValueError(f"confusion_matrix: {name} has values outside 0..{num_classes - 1}")
    return np.bincount(t * num_classes + p, minlength=num_classes * num_classes).reshape(num_classes, num_classes)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks of one shape (1.0 when both are empty)."""
    union = int(np.count_nonzero(a | b))
    return 1.0 if union == 0 else int(np.count_nonzero(a & b)) / union


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a proportion: ``(low, high)`` in [0, 1] (``(nan, nan)`` for ``n == 0``)."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def bootstrap_median_interval(
    values: np.ndarray, resamples: int = 2000, level: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Percentile-bootstrap interval of the median of ``values (N,)`` (NaNs dropped; ``(nan, nan)`` if empty)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    medians = np.median(v[rng.integers(0, len(v), size=(resamples, len(v)))], axis=1)
    alpha = (1.0 - level) / 2
    return float(np.quantile(medians, alpha)), float(np.quantile(medians, 1 - alpha))


@dataclass(frozen=True)
class PairedNE:
    """Two models' NE on the same samples and their difference ``b - a`` with a bootstrap interval.

    Attributes:
        a, b: NE ("Avg.") of each model on all samples.
        diff: ``b - a`` (negative: ``b`` is better).
        low, high: percentile-bootstrap interval of ``diff``, resampling samples (the same draw for both models).
        n: number of samples.
    """

    a: float
    b: float
    diff: float
    low: float
    high: float
    n: int


def paired_ne_difference(
    dist_a: np.ndarray,
    dist_b: np.ndarray,
    visible: np.ndarray,
    resamples: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> PairedNE:
    """NE of two models scored on the same samples, paired: every bootstrap draw resamples the samples once and
    recomputes both NEs on it (per-landmark means over the visible entries, then their mean, as
    :func:`normalized_error`), so the interval of the difference is not inflated by the samples' spread.

    Args:
        dist_a, dist_b: (N, K) per-landmark normalised distances (:attr:`NEResult.distances`, any swap-if-better
            already applied per sample), NaN where not visible.
        visible: (N, K) mask; the same ground truth for both.

    Raises:
        ValueError: for mismatched shapes or no sample.
    """
    da, db = np.asarray(dist_a, np.float64), np.asarray(dist_b, np.float64)
    vis = np.asarray(visible) != 0
    if da.shape != db.shape or da.shape != vis.shape or da.ndim != 2:
        raise ValueError(f"paired_ne_difference: distances {da.shape} / {db.shape} and visible {vis.shape} must be "
                         "the same (N, K)")  # fmt: skip
    n = da.shape[0]
    if n == 0:
        raise ValueError("paired_ne_difference: no sample")
    rng = np.random.default_rng(seed)
    # row 0: every sample once (the NE itself); the other rows: how often each sample is drawn in one resample
    draws = rng.multinomial(n, np.full(n, 1.0 / n), size=resamples)
    weights = np.vstack([np.ones((1, n)), draws]).astype(np.float64)
    counts = weights @ vis.astype(np.float64)

    def ne(d: np.ndarray) -> np.ndarray:
        per_landmark = np.divide(weights @ np.where(vis, d, 0.0), counts, out=np.full(counts.shape, np.nan),
                                 where=counts > 0)  # fmt: skip
        return np.array([mean_over_landmarks(row) for row in per_landmark])

    ne_a, ne_b = ne(da), ne(db)
    diffs = ne_b[1:] - ne_a[1:]
    alpha = (1.0 - level) / 2
    return PairedNE(float(ne_a[0]), float(ne_b[0]), float(ne_b[0] - ne_a[0]), float(np.quantile(diffs, alpha)),
                    float(np.quantile(diffs, 1 - alpha)), n)  # fmt: skip
