"""Metrics against values computed by hand on small arrays (the reasoning is in the comments)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from cml.data.tables import CATEGORY_NAMES, category_index
from cml.metrics import (
    attribute_recall_at_k,
    bootstrap_median_interval,
    confusion_matrix,
    cross_dataset_topk,
    ctu_allowed_categories,
    ctu_target_sets,
    iou,
    mask_logits_to_targets,
    mean_over_landmarks,
    normalized_error,
    paired_ne_difference,
    topk_accuracy,
    wilson_interval,
)

NAN = float("nan")


def frozen(a: np.ndarray) -> np.ndarray:
    """A read-only copy: any in-place write by the code under test raises."""
    out = np.array(a)
    out.setflags(write=False)
    return out


def two_sample_case() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample 0: L.Col off by (10, 0), R.Col off by (30, 80), L.Slv exact. Sample 1: L.Col off by (0, 40)."""
    true = np.zeros((2, 8, 2), np.float32)
    true[0, :3] = [[20, 30], [60, 30], [10, 100]]
    true[1, 0] = [50, 50]
    true[1, 1:] = np.nan  # invisible coordinates may be anything
    pred = np.full((2, 8, 2), 7.0, np.float32)
    pred[0, :3] = [[30, 30], [90, 110], [10, 100]]
    pred[1, 0] = [50, 90]
    visible = np.zeros((2, 8), np.uint8)
    visible[0, :3] = 1
    visible[1, 0] = 1
    return pred, true, visible


def test_ne_matches_hand_computation_with_shared_size() -> None:
    pred, true, visible = two_sample_case()
    # (w, h) = (100, 200): sample 0 L.Col (10/100, 0) -> 0.1; R.Col (30/100, 80/200) = (0.3, 0.4) -> 0.5;
    # L.Slv 0. Sample 1 L.Col (0, 40/200) -> 0.2.
    res = normalized_error(frozen(pred), frozen(true), frozen(visible), (100, 200))
    expected = [0.15, 0.5, 0.0] + [NAN] * 5  # L.Col = mean(0.1, 0.2); the last five are never visible
    np.testing.assert_allclose(res.per_landmark, expected, equal_nan=True)
    assert res.average == pytest.approx((0.15 + 0.5 + 0.0) / 3)  # mean of the 3 landmarks that have a value
    np.testing.assert_allclose(res.per_sample, [0.2, 0.2])  # (0.1 + 0.5 + 0) / 3 and 0.2
    assert res.counts.tolist() == [2, 1, 1, 0, 0, 0, 0, 0]
    assert res.num_samples == 2 and res.num_swapped == 0
    assert np.isnan(res.distances[1, 1]) and res.distances[0, 1] == pytest.approx(0.5)


def test_ne_average_weighs_landmarks_not_points() -> None:
    pred, true, visible = two_sample_case()
    res = normalized_error(pred, true, visible, (100, 200))
    mean_of_points = (0.1 + 0.5 + 0.0 + 0.2) / 4  # 0.2, what a point-weighted mean would give
    assert res.average == pytest.approx(0.65 / 3) and res.average != pytest.approx(mean_of_points)


def test_ne_normalises_x_by_width_and_y_by_height_per_sample() -> None:
    pred, true, visible = two_sample_case()
    sizes = np.array([[100, 100], [200, 50]], np.float64)  # (w, h) per sample
    pred[1, 0] = [70, 55]  # off by (20, 5) -> (20/200, 5/50) = (0.1, 0.1) -> sqrt(0.02)
    res = normalized_error(pred, true, visible, frozen(sizes))
    # sample 0 now with (100, 100): L.Col 0.1, R.Col (0.3, 0.8) -> sqrt(0.73), L.Slv 0
    np.testing.assert_allclose(res.per_landmark[:3], [(0.1 + math.sqrt(0.02)) / 2, math.sqrt(0.73), 0.0])
    # with (w, h) read the wrong way round, sample 1 would be (20/50, 5/200) = (0.4, 0.025)
    assert res.per_sample[1] == pytest.approx(math.sqrt(0.02))


def swap_case() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image 0: collars predicted the wrong way round. Image 1: a correct prediction that a swap would ruin."""
    true = np.zeros((2, 8, 2), np.float64)
    pred = np.zeros((2, 8, 2), np.float64)
    visible = np.zeros((2, 8), bool)
    # image 0: true L.Col (10, 10), R.Col (90, 10), L.Slv (20, 50) visible; R.Slv not annotated.
    true[0, :3] = [[10, 10], [90, 10], [20, 50]]
    visible[0, :3] = True
    pred[0, :4] = [[90, 10], [10, 10], [20, 50], [80, 50]]
    # image 1: true L.Hem (30, 90), R.Hem (70, 90); prediction exact.
    true[1, 6:] = [[30, 90], [70, 90]]
    pred[1, 6:] = [[30, 90], [70, 90]]
    visible[1, 6:] = True
    return pred, true, visible


def test_swap_if_better_keeps_the_lower_error_version_per_image() -> None:
    pred, true, visible = swap_case()
    size = (100, 100)
    plain = normalized_error(pred, true, visible, size)
    # image 0 as predicted: L.Col 0.8, R.Col 0.8, L.Slv 0 -> mean 1.6 / 3.
    assert plain.per_sample[0] == pytest.approx(1.6 / 3)
    res = normalized_error(frozen(pred), frozen(true), frozen(visible), size, swap_if_better=True)
    # image 0 swapped: L.Col <- pred R.Col (10, 10): 0; R.Col <- pred L.Col (90, 10): 0;
    # L.Slv <- pred R.Slv (80, 50) vs (20, 50): 0.6 -> mean 0.2 < 0.533, so the swap is kept.
    # image 1 swapped: both hems off by 0.4 -> 0.4 > 0, so the original is kept.
    assert res.swapped.tolist() == [True, False]
    assert res.num_swapped == 1
    np.testing.assert_allclose(res.per_sample, [0.2, 0.0])
    np.testing.assert_allclose(res.per_landmark, [0.0, 0.0, 0.6, NAN, NAN, NAN, 0.0, 0.0], equal_nan=True)
    assert res.average == pytest.approx(0.6 / 5)
    # the rule never makes an image worse
    assert np.all(res.per_sample <= plain.per_sample + 1e-12)


def test_swap_tie_keeps_the_original() -> None:
    true = np.zeros((1, 8, 2))
    pred = np.zeros((1, 8, 2))
    visible = np.zeros((1, 8))
    true[0, 0] = [50, 50]
    pred[0, 0] = [60, 50]  # as predicted: 0.1
    pred[0, 1] = [40, 50]  # swapped, L.Col takes pred R.Col: |(40, 50) - (50, 50)| / 100 = 0.1 as well
    visible[0, 0] = 1
    res = normalized_error(pred, true, visible, (100, 100), swap_if_better=True)
    assert res.swapped.tolist() == [False]
    assert res.per_sample[0] == pytest.approx(0.1)


def test_ne_no_visible_landmark_anywhere_gives_nan_without_warnings() -> None:
    pred, true, _ = two_sample_case()
    with np.errstate(all="raise"), warnings.catch_warnings():
        warnings.simplefilter("error")
        res = normalized_error(pred, true, np.zeros((2, 8)), (100, 100), swap_if_better=True)
    assert np.all(np.isnan(res.per_landmark)) and math.isnan(res.average)
    assert np.all(np.isnan(res.per_sample)) and res.counts.sum() == 0 and res.num_swapped == 0


def test_ne_rejects_bad_input_with_named_argument() -> None:
    pred, true, visible = two_sample_case()
    with pytest.raises(ValueError, match="image_size"):
        normalized_error(pred, true, visible, (0, 100))
    with pytest.raises(ValueError, match="visible"):
        normalized_error(pred, true, visible[:, :4], (100, 100))
    with pytest.raises(ValueError, match="flip_indices"):
        normalized_error(pred, true, visible, (100, 100), flip_indices=(0, 0, 1, 2, 3, 4, 5, 6))
    bad = pred.copy()
    bad[0, 1, 0] = np.nan  # visible landmark
    with pytest.raises(ValueError, match=r"pred.*sample 0, landmark 1"):
        normalized_error(bad, true, visible, (100, 100))
    bad = pred.copy()
    bad[1, 5] = np.nan  # invisible landmark: fine
    assert normalized_error(bad, true, visible, (100, 200)).per_landmark[0] == pytest.approx(0.15)


def test_inputs_not_mutated_by_any_metric() -> None:
    pred, true, visible = swap_case()
    copies = [a.copy() for a in (pred, true, visible)]
    normalized_error(pred, true, visible, (100, 100), swap_if_better=True)
    for before, after in zip(copies, (pred, true, visible), strict=True):
        np.testing.assert_array_equal(before, after)
    logits = np.array([[0.0, 2.0, 1.0], [1.0, 0.0, 3.0]])
    keep = logits.copy()
    mask_logits_to_targets(logits, [1])
    cross_dataset_topk(logits, [(1,), (0, 2)], ks=(1,))
    topk_accuracy(logits, np.array([1, -1]), ks=(1,))
    np.testing.assert_array_equal(logits, keep)


def test_mean_over_landmarks() -> None:
    assert mean_over_landmarks([0.1, NAN, 0.3]) == pytest.approx(0.2)
    assert math.isnan(mean_over_landmarks([NAN, NAN]))


def topk_logits() -> tuple[np.ndarray, np.ndarray]:
    logits = np.array(
        [
            [0.1, 0.5, 0.2, 0.9, 0.0],  # target 1: only 0.9 is higher -> rank 2
            [3.0, 1.0, 2.0, 0.0, -1.0],  # target 0: highest -> rank 1
            [9.0, 9.0, 9.0, 9.0, 9.0],  # target -1: ignored
            [0.0, 0.0, 0.0, 0.0, 1.0],  # target 3: class 4 higher, ties 0, 1, 2 go first -> rank 5
        ]
    )
    return logits, np.array([1, 0, -1, 3])


def test_topk_accuracy_hand_computed_with_ignore_and_ties() -> None:
    logits, target = topk_logits()
    acc = topk_accuracy(frozen(logits), frozen(target), ks=(1, 3, 5))
    assert acc == {1: pytest.approx(1 / 3), 3: pytest.approx(2 / 3), 5: pytest.approx(1.0)}
    acc = topk_accuracy(logits, target, ks=(1, 3, 5), valid_mask=np.array([True, False, True, True]))
    assert acc == {1: 0.0, 3: 0.5, 5: 1.0}  # samples 0 and 3 only


def test_topk_accuracy_edge_cases() -> None:
    logits, _ = topk_logits()
    assert all(math.isnan(v) for v in topk_accuracy(logits, np.full(4, -1), ks=(1, 3)).values())
    with pytest.raises(ValueError, match="k=6"):
        topk_accuracy(logits, np.zeros(4, int), ks=(1, 6))
    with pytest.raises(ValueError, match="target"):
        topk_accuracy(logits, np.array([0, 1, 2, 5]))
    with pytest.raises(ValueError, match="NaN"):
        topk_accuracy(np.full((1, 5), np.nan), np.array([0]))


def test_attribute_recall_is_a_macro_average_over_attributes_with_positives() -> None:
    scores = np.array(
        [
            [0.9, 0.1, 0.8, 0.3],  # top2 {0, 2}, top1 {0}
            [0.2, 0.7, 0.6, 0.1],  # top2 {1, 2}, top1 {1}
            [0.5, 0.4, 0.3, 0.9],  # top2 {3, 0}, top1 {3}
            [0.6, 0.0, 0.1, 0.2],  # top2 {0, 3}, top1 {0}
        ]
    )
    target = np.array([[1, 1, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]])
    # k=2: attr 0 positive in images 0, 2, 3, all in top2 -> 1; attr 1 in 0 (miss), 1 (hit) -> 1/2;
    #      attrs 2, 3 have no positive and are left out -> (1 + 1/2) / 2 = 0.75.
    # k=1: attr 0 hits in images 0, 3 of 3 -> 2/3; attr 1 hit in image 1 of 2 -> 1/2 -> 7/12
    #      (a pooled recall would give 3/5 instead).
    rec = attribute_recall_at_k(frozen(scores), frozen(target), ks=(1, 2))
    assert rec[2] == pytest.approx(0.75)
    assert rec[1] == pytest.approx(7 / 12)
    with pytest.raises(ValueError, match="-1 to 0"):
        attribute_recall_at_k(scores, target - 1, ks=(1,))
    assert math.isnan(attribute_recall_at_k(scores, np.zeros_like(target), ks=(1,))[1])


def test_mask_logits_to_targets() -> None:
    logits = np.array([[1.0, 5.0, 2.0, 4.0]])
    out = mask_logits_to_targets(logits, [0, 2])
    assert out.tolist() == [[1.0, -np.inf, 2.0, -np.inf]]
    with pytest.raises(ValueError, match="allowed"):
        mask_logits_to_targets(logits, [])
    with pytest.raises(ValueError, match=r"0\.\.3"):
        mask_logits_to_targets(logits, [4])


def test_cross_dataset_topk_masks_and_counts_set_membership() -> None:
    logits = np.array(
        [
            [9.0, 1.0, 3.0, 0.0, 2.0, 8.0],  # set {1, 2}: masked to {1, 2, 4} -> top1 = 2 (hit); unmasked 0 (miss)
            [0.0, 5.0, 1.0, 0.0, 4.0, 0.0],  # set {4}: top1 = 1 (miss), top2 = {1, 4} (hit)
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # empty set (towel): excluded
            [0.0, 1.0, 2.0, 0.0, 3.0, 0.0],  # set {1, 2}: top1 = 4 (miss), top2 = {4, 2} (hit)
        ]
    )
    sets = [(1, 2), (4,), (), (1, 2)]
    res = cross_dataset_topk(frozen(logits), sets, ks=(1, 2))
    assert res.accuracy == {1: pytest.approx(1 / 3), 2: 1.0}
    assert (res.num_evaluated, res.num_excluded) == (3, 1)
    unmasked = cross_dataset_topk(logits, sets, ks=(1,), allowed=range(6))
    assert unmasked.accuracy[1] == 0.0  # top1 = 0, 1, 4: none in its set
    with pytest.raises(ValueError, match="not in allowed"):
        cross_dataset_topk(logits, sets, ks=(1,), allowed=[1, 2])


def test_cross_dataset_topk_on_ctu_types() -> None:
    sets = ctu_target_sets(["pants", "towel", "tshirt"])
    jeans, jeggings, joggers, leggings = 25, 26, 28, 29  # positions in DeepFashion's list_category_cloth.txt
    assert sets[0] == (jeans, jeggings, joggers, leggings) and sets[1] == ()
    assert CATEGORY_NAMES[joggers] == "Joggers"
    allowed = ctu_allowed_categories()
    assert category_index("Dress") not in allowed and joggers in allowed
    logits = np.zeros((3, 50))
    logits[0, category_index("Dress")] = 10.0  # not a CTU class: masked away
    logits[0, joggers] = 5.0
    logits[2, category_index("Dress")] = 10.0
    logits[2, category_index("Sweater")] = 5.0  # tshirt -> Tee only: a miss at top-1
    res = cross_dataset_topk(logits, sets, ks=(1,), allowed=allowed)
    assert res.accuracy[1] == 0.5 and res.num_excluded == 1


def test_confusion_matrix_rows_true_columns_pred() -> None:
    cm = confusion_matrix(frozen(np.array([0, 1, 1, 2, 0])), frozen(np.array([0, 1, 2, 2, -1])), 3)
    assert cm.dtype == np.int64
    assert cm.tolist() == [[1, 0, 0], [0, 1, 0], [0, 1, 1]]  # the last sample has no category and is skipped
    with pytest.raises(ValueError, match="pred"):
        confusion_matrix(np.array([3]), np.array([0]), 3)


def test_wilson_interval_matches_the_closed_form() -> None:
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    lo0, hi0 = wilson_interval(0, 30)
    assert lo0 == 0.0 and hi0 == pytest.approx(0.1135, abs=1e-4)
    assert all(np.isnan(wilson_interval(0, 0)))


def test_bootstrap_interval_brackets_the_median_and_is_seeded() -> None:
    v = np.random.default_rng(0).normal(10.0, 2.0, 200)
    lo, hi = bootstrap_median_interval(v)
    assert lo < np.median(v) < hi and hi - lo < 1.5
    assert bootstrap_median_interval(v) == (lo, hi)
    assert bootstrap_median_interval(np.array([np.nan, 3.0, 3.0]))[0] == 3.0


def test_iou_of_masks() -> None:
    a = np.zeros((4, 5), bool)
    b = np.zeros((4, 5), bool)
    a[0, :4] = True  # 4 pixels
    b[0, 2:] = True  # 3 pixels, 2 shared: IoU 2 / 5
    assert iou(frozen(a), frozen(b)) == pytest.approx(0.4)
    assert iou(a, a) == 1.0 and iou(a, ~a) == 0.0
    assert iou(np.zeros((3, 3), bool), np.zeros((3, 3), bool)) == 1.0  # both empty: nothing to disagree on


def test_paired_ne_difference_matches_the_ne_and_pairs_the_draws() -> None:
    rng = np.random.default_rng(0)
    true = rng.uniform(0, 100, (200, 8, 2))
    vis = rng.random((200, 8)) > 0.2
    # per-sample difficulty shared by both models: a large spread between samples, a small, consistent gap
    spread = rng.uniform(0.5, 20.0, (200, 1, 1))
    pred_a = true + spread * rng.standard_normal((200, 8, 2))
    pred_b = true + 1.05 * (pred_a - true)
    ne_a = normalized_error(pred_a, true, vis, (100, 100))
    ne_b = normalized_error(pred_b, true, vis, (100, 100))
    p = paired_ne_difference(ne_a.distances, ne_b.distances, vis)
    assert p.n == 200
    assert p.a == pytest.approx(ne_a.average) and p.b == pytest.approx(ne_b.average)
    assert p.diff == pytest.approx(0.05 * ne_a.average)
    # B is worse on every sample: the paired interval excludes 0 although each model's own NE varies far more
    assert 0 < p.low < p.diff < p.high < 0.1 * ne_a.average
    same = paired_ne_difference(ne_a.distances, ne_a.distances, vis)
    assert same.diff == same.low == same.high == 0.0
    with pytest.raises(ValueError, match="same"):
        paired_ne_difference(ne_a.distances, ne_b.distances[:10], vis)
