"""Rotation and elastic warp carry landmarks exactly, never drop them, and replay from a seed."""

from __future__ import annotations

import math
import warnings
from types import MappingProxyType

import cv2
import numpy as np
import pytest

from cml.data.transforms import (
    ElasticWarp,
    GaussianImpulseField,
    RandomRotate,
    apply_maps,
    build_augment,
    perimeter_points,
    rotation_matrix,
    sample_bilinear,
    sample_elastic_field,
)

SIZE = 224
#: The generalised form (many weak impulses, alpha applied once): what the tests below of exactness under strong,
#: dense fields use. The published recipe (3 impulses, alpha applied twice) has tests of its own.
MANY = MappingProxyType({"n_samples": 1000, "alpha_scaling": "once"})
PUBLISHED = MappingProxyType({"n_samples": 3, "alpha": 100.0, "sigma": 10.0, "alpha_scaling": "published"})


def closed_form(field: GaussianImpulseField, pts: np.ndarray) -> np.ndarray:
    """Reference d(p) in float64, straight from the definition: sum_i a_i exp(-|p - c_i|^2 / 2 s^2) / (2 pi s^2)."""
    u = pts[:, None, :] - field.centres[None, :, :].astype(np.float64)
    g = np.exp(-(u**2).sum(-1) / (2 * field.sigma**2)) / (2 * math.pi * field.sigma**2)
    return g @ field.amplitudes


def blob_image(shape: tuple[int, int], centres: np.ndarray, radius: float = 1.5) -> np.ndarray:
    """(H, W, 3) uint8 black image with a bright Gaussian dot at each (x, y) centre (sub-pixel)."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.zeros((h, w))
    for cx, cy in centres:
        img += np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * radius**2))
    return np.repeat(np.clip(img * 255, 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def centroid_near(img: np.ndarray, xy: np.ndarray, window: int = 6) -> np.ndarray:
    """Intensity-weighted centroid (x, y) of channel 0 within ``window`` px of ``xy``."""
    x0, y0 = int(round(xy[0])), int(round(xy[1]))
    ys, xs = slice(max(y0 - window, 0), y0 + window + 1), slice(max(x0 - window, 0), x0 + window + 1)
    patch = img[ys, xs, 0].astype(np.float64)
    yy, xx = np.mgrid[ys, xs]
    return np.array([(patch * xx).sum(), (patch * yy).sum()]) / patch.sum()


# ----------------------------------------------------------------------------------------------------------------
# Elastic warp
# ----------------------------------------------------------------------------------------------------------------


def test_closed_form_field_equals_gaussian_blur_of_the_impulse_images() -> None:
    """The closed form is the paper's blur (unit-integral kernel), so alpha means what the docstring says."""
    rng = np.random.default_rng(0)
    h, w, sigma = 120, 160, 6.0
    field = sample_elastic_field((h, w), 300, 100.0, sigma, rng)
    impulses = np.zeros((h, w, 2), np.float64)
    np.add.at(impulses, (field.centres[:, 1], field.centres[:, 0]), field.amplitudes)
    k = int(2 * round(6 * sigma) + 1)
    blurred = np.stack(
        [cv2.GaussianBlur(impulses[..., c], (k, k), sigma, borderType=cv2.BORDER_CONSTANT) for c in range(2)], -1
    )
    yy, xx = np.mgrid[0:h:3, 0:w:3]
    pts = np.stack([xx.ravel(), yy.ravel()], 1).astype(np.float64)
    d, _ = field.evaluate(pts)
    np.testing.assert_allclose(d, blurred[yy.ravel(), xx.ravel()], atol=1e-4)
    # A lone impulse of amplitude a moves its centre by a / (2 pi sigma^2) (the docstring's peak statement).
    lone = GaussianImpulseField(np.array([[50, 40]]), np.array([[100.0, -30.0]]), 10.0, (100, 100))
    np.testing.assert_allclose(
        lone.evaluate(np.array([[50.0, 40.0]]))[0][0], [100 / (200 * math.pi), -30 / (200 * math.pi)]
    )


def test_impulses_are_uniform_over_the_pixels_and_the_amplitude_range() -> None:
    """The published draw: nS positions uniform over the image's pixels, amplitudes uniform in [-A, A] per axis."""
    h, w, n, amplitude = 5, 7, 350_000, 250.0
    field = sample_elastic_field((h, w), n, amplitude, 1.0, np.random.default_rng(3))
    assert field.centres.dtype == np.int64 and field.amplitudes.shape == (n, 2)
    counts = np.bincount(field.centres[:, 1] * w + field.centres[:, 0], minlength=h * w)
    assert len(counts) == h * w  # every position inside the image
    expected = n / (h * w)
    assert np.abs(counts - expected).max() < 5 * math.sqrt(expected)  # every pixel equally likely
    assert np.abs(field.amplitudes).max() <= amplitude
    bins = np.histogram(field.amplitudes, bins=10, range=(-amplitude, amplitude))[0]
    assert np.abs(bins - 2 * n / 10).max() < 5 * math.sqrt(2 * n / 10)
    assert abs(float(np.corrcoef(field.amplitudes.T)[0, 1])) < 0.01  # x and y drawn independently


def test_jacobian_matches_finite_differences() -> None:
    field = sample_elastic_field((SIZE, SIZE), 1000, 400.0, 10.0, np.random.default_rng(1))
    pts = np.random.default_rng(2).uniform(0, SIZE, (20, 2))
    d, jac = field.evaluate(pts)
    np.testing.assert_allclose(d, closed_form(field, pts), atol=1e-5)
    eps = 1e-4
    for j, e in enumerate(np.eye(2)):
        numeric = (closed_form(field, pts + eps * e) - closed_form(field, pts - eps * e)) / (2 * eps)
        np.testing.assert_allclose(jac[:, :, j], numeric, atol=1e-5)


@pytest.mark.parametrize(("n_samples", "alpha"), [(1000, 100.0), (1000, 800.0), (30000, 100.0)])
def test_remap_maps_follow_the_closed_form(n_samples: int, alpha: float) -> None:
    """The up-sampled maps stay within a few hundredths of a pixel of p + d(p) at every pixel."""
    field = sample_elastic_field((SIZE, SIZE), n_samples, alpha, 10.0, np.random.default_rng(n_samples))
    maps = field.remap_maps()
    assert maps.shape == (SIZE, SIZE, 2) and maps.dtype == np.float32
    yy, xx = np.mgrid[0:SIZE:5, 0:SIZE:5]
    yy[-1], xx[:, -1] = SIZE - 1, SIZE - 1  # borders included
    pts = np.stack([xx.ravel(), yy.ravel()], 1).astype(np.float64)
    exact = pts + np.concatenate([field.evaluate(chunk)[0] for chunk in np.array_split(pts, 20)])
    assert np.abs(maps[yy.ravel(), xx.ravel()] - exact).max() < 0.06


@pytest.mark.parametrize(("shape", "n_samples"), [((224, 224), 3), ((480, 640), 3), ((100, 130), 32)])
def test_few_impulse_maps_are_exact_at_every_pixel(shape: tuple[int, int], n_samples: int) -> None:
    """With few impulses the maps are p + d(p) at every pixel to float32 rounding, and OpenCV warps with them
    exactly as with the same maps stored interleaved."""
    h, w = shape
    field = sample_elastic_field(shape, n_samples, 1e4, 10.0, np.random.default_rng(n_samples))
    maps = field.remap_maps()
    assert maps.shape == (h, w, 2) and maps.dtype == np.float32
    grid = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).reshape(-1, 2).astype(np.float64)
    exact = grid + np.concatenate([closed_form(field, chunk) for chunk in np.array_split(grid, 40)])
    assert np.abs(maps.reshape(-1, 2) - exact).max() < 1e-4  # float32 spacing at 640 px is 6e-5
    assert np.abs(maps.reshape(-1, 2) - grid).max() > 1.0  # the field does move pixels
    image = (np.random.default_rng(0).random((h, w, 3)) * 255).astype(np.uint8)
    interleaved = np.ascontiguousarray(maps)
    for interpolation in (cv2.INTER_LINEAR, cv2.INTER_NEAREST):
        expected = cv2.remap(image, interleaved, None, interpolation, borderMode=cv2.BORDER_REFLECT_101)
        assert np.array_equal(apply_maps(image, maps, interpolation), expected)


def test_many_impulses_on_a_large_image_use_neighbour_lists_and_stay_exact() -> None:
    field = sample_elastic_field((480, 640), 5000, 300.0, 10.0, np.random.default_rng(4))
    lms = np.random.default_rng(5).uniform(0, [640, 480], (12, 2))
    got, converged = field.invert(lms)
    assert converged.all()
    assert np.abs(got + closed_form(field, got) - lms).max() < 1e-3


def test_thousand_warps_track_every_landmark_to_the_true_inverse() -> None:
    """1,000 warps of a 224 x 224 image through the Compose: p + d(p) == L within 0.1 px, checked on the closed
    form and on the actual remap maps; every row comes back in order and none is lost."""
    image = np.zeros((SIZE, SIZE, 3), np.uint8)
    rng = np.random.default_rng(7)
    worst_closed = worst_maps = 0.0
    checked = 0
    for i, alpha in enumerate(np.resize([100.0, 250.0, 400.0], 1000)):
        aug = build_augment(None, {**MANY, "p": 1.0, "alpha": float(alpha)}, seed=i)
        lms = rng.uniform(-10, SIZE + 10, (8, 2)).astype(np.float32)  # some start outside the image
        out = aug(image=image, keypoints=lms, bboxes=[])
        got = np.asarray(out["keypoints"], np.float64)
        assert got.shape == (8, 2)
        params = aug.transforms[0].params
        field, maps = params["field"], params["maps"]
        closed = np.abs(got + closed_form(field, got) - lms).max(axis=1)
        worst_closed = max(worst_closed, float(closed.max()))
        inside = (got >= 0).all(axis=1) & (got[:, 0] <= SIZE - 1) & (got[:, 1] <= SIZE - 1)
        via_maps = np.abs(sample_bilinear(maps, got[inside]) - lms[inside]).max(axis=1, initial=0.0)
        worst_maps = max(worst_maps, float(via_maps.max(initial=0.0)))
        # No landmark is lost: one well inside the input image (farther than the largest shift) stays inside.
        shift = float(np.abs(maps - np.stack(np.meshgrid(np.arange(SIZE), np.arange(SIZE)), -1)).max())
        well_inside = ((lms >= shift + 1) & (lms <= SIZE - 2 - shift)).all(axis=1)
        assert inside[well_inside].all()
        checked += int(inside.sum())
    assert worst_closed < 1e-3, worst_closed
    assert worst_maps < 0.1, worst_maps
    assert checked > 5000


def test_warped_coordinate_image_reads_back_each_landmark() -> None:
    """Image content agrees with keypoints: warp an image whose pixels hold their own (x, y); sampled at a moved
    landmark it reads back the landmark's input position (cv2.remap's 1/32-px quantisation included)."""
    yy, xx = np.mgrid[0:SIZE, 0:SIZE].astype(np.float32)
    image = np.stack([xx, yy, np.zeros_like(xx)], -1)
    rng = np.random.default_rng(3)
    for seed in range(30):
        aug = build_augment(None, {**MANY, "p": 1.0, "alpha": 800.0}, seed=seed)
        lms = rng.uniform(5, SIZE - 6, (8, 2)).astype(np.float32)
        out = aug(image=image, keypoints=lms, bboxes=[])
        got = np.asarray(out["keypoints"], np.float64)
        read = sample_bilinear(out["image"][..., :2], got)
        assert np.abs(read - lms).max() < 0.1


def test_warped_dot_lies_under_its_landmark() -> None:
    """A bright dot drawn at a landmark ends up under the moved landmark (to the dot centroid's second-order bias
    under a non-uniform Jacobian), while the forward guess L + d(L) misses it."""
    lms = np.array([[60.3, 50.7], [150.2, 80.9], [100.5, 170.1], [180.8, 190.4], [40.6, 140.2]])
    image = blob_image((SIZE, SIZE), lms, radius=1.2)
    naive_misses = 0
    for seed in range(10):
        aug = build_augment(None, {**MANY, "p": 1.0, "alpha": 400.0}, seed=seed)
        out = aug(image=image, keypoints=lms.astype(np.float32), bboxes=[])
        got = np.asarray(out["keypoints"], np.float64)
        field = aug.transforms[0].params["field"]
        forward = lms + closed_form(field, lms)
        for k in range(len(lms)):
            c = centroid_near(out["image"], got[k], window=5)
            assert np.linalg.norm(c - got[k]) < 0.3, (seed, k, c, got[k])
            naive_misses += int(np.linalg.norm(c - forward[k]) > 0.6)
    assert naive_misses >= 20  # the warps are strong enough that the forward mapping would fail this test


def test_elastic_bbox_encloses_the_moved_outline() -> None:
    box = [40.0, 50.0, 180.0, 200.0]
    aug = build_augment(None, {**MANY, "p": 1.0, "alpha": 800.0}, seed=3)
    out = aug(image=np.zeros((SIZE, SIZE, 3), np.uint8), keypoints=np.zeros((0, 2), np.float32), bboxes=[box])
    field = aug.transforms[0].params["field"]
    corners = np.array([[40.0, 50.0], [180.0, 50.0], [180.0, 200.0], [40.0, 200.0]])
    moved = field.invert(corners)[0]
    got = np.asarray(out["bboxes"][0])
    assert (moved >= got[:2] - 1e-6).all() and (moved <= got[2:] + 1e-6).all()  # the corners are inside
    outline = field.invert(perimeter_points(np.array(box), per_edge=200))[0]  # the whole warped outline
    np.testing.assert_allclose(got, [*outline.min(0), *outline.max(0)], atol=1.0)


def test_fold_is_solved_or_reported() -> None:
    """A field strong enough to fold the image: every landmark still gets an exact solution, the nearest one."""
    field = GaussianImpulseField(np.array([[100, 100]]), np.array([[30000.0, 0.0]]), 10.0, (200, 200))
    xs = np.linspace(60.0, 160.0, 41)
    targets = np.stack([xs, np.full_like(xs, 100.0)], 1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got, converged = field.invert(targets)
    assert converged.all()
    assert np.abs(got + field.evaluate(got)[0] - targets).max() < 1e-3
    # Along y = 100 the map is 1-D: x + d(x); brute-force all solutions and check the nearest one was taken.
    grid = np.linspace(0.0, 200.0, 200001)
    forward = grid + field.evaluate(np.stack([grid, np.full_like(grid, 100.0)], 1))[0][:, 0]
    for (tx, _), (gx, _) in zip(targets, got, strict=True):
        crossings = grid[np.flatnonzero(np.diff(np.sign(forward - tx)) != 0)]
        assert abs(gx - tx) <= np.abs(crossings - tx).min() + 0.01


def solution_regions(field: GaussianImpulseField, target: np.ndarray, size: int) -> int:
    """Brute force: the number of separate places inside the image whose source is ``target``."""
    return solutions_in_box(field, target, (0.0, 0.0), (size - 1.0, size - 1.0))


def solutions_in_box(
    field: GaussianImpulseField, target: np.ndarray, lo: tuple[float, float], hi: tuple[float, float]
) -> int:
    """Brute force: the number of separate places in the box ``lo..hi`` (x, y) whose source is ``target``: connected
    regions of a 0.5 px grid where ``|p + d(p) - target| < 1.5`` px whose misfit, searched again on a 0.02 px grid
    around their best node, falls below 0.05 px (a near miss is no solution)."""
    xs = np.arange(lo[0], hi[0] + 1e-9, 0.5)
    ys = np.arange(lo[1], hi[1] + 1e-9, 0.5)
    grid = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    misfit = np.linalg.norm(grid + closed_form(field, grid) - target, axis=1)
    n, labels = cv2.connectedComponents((misfit < 1.5).astype(np.uint8).reshape(len(ys), len(xs)), connectivity=8)
    fine = np.stack(np.meshgrid(np.arange(-1.0, 1.0, 0.02), np.arange(-1.0, 1.0, 0.02)), -1).reshape(-1, 2)
    found = 0
    for c in range(1, n):
        best = grid[np.argmin(np.where(labels.ravel() == c, misfit, np.inf))]
        around = best + fine
        found += int(np.linalg.norm(around + closed_form(field, around) - target, axis=1).min() < 0.05)
    return found


def test_published_recipe_is_the_blur_of_the_impulses_times_alpha() -> None:
    """The default is the published code: impulses alpha * U(-1, 1), normalised Gaussian blur, times alpha again;
    the peak shift of one impulse is alpha^2 / (2 pi sigma^2) (15.9 px for alpha 100, sigma 10)."""
    warp = ElasticWarp()
    assert (warp.n_samples, warp.alpha, warp.sigma, warp.p, warp.alpha_scaling) == (3, 100.0, 10.0, 0.6, "published")
    assert warp.peak_shift_px((SIZE, SIZE)) == pytest.approx(100.0**2 / (2 * math.pi * 100.0))
    aug = build_augment(None, {**PUBLISHED, "p": 1.0}, seed=5)
    image = np.zeros((SIZE, SIZE, 3), np.uint8)
    aug(image=image, keypoints=np.zeros((0, 2), np.float32), bboxes=[])
    field = aug.transforms[0].params["field"]
    impulses = np.zeros((2, SIZE, SIZE), np.float64)
    for (cx, cy), a in zip(field.centres, field.amplitudes / 100.0, strict=True):  # alpha * U(-1, 1) impulses
        impulses[:, cy, cx] += a
    assert np.abs(field.amplitudes / 100.0).max() <= 100.0
    blurred = np.stack([100.0 * cv2.GaussianBlur(impulses[c], (0, 0), 10.0, borderType=cv2.BORDER_CONSTANT)
                        for c in range(2)], -1)  # fmt: skip
    inner = (slice(40, SIZE - 40), slice(40, SIZE - 40))  # away from the kernel's truncation at the border
    grid = np.stack(np.meshgrid(np.arange(SIZE), np.arange(SIZE)), -1).astype(np.float64)
    np.testing.assert_allclose(closed_form(field, grid[inner].reshape(-1, 2)), blurred[inner].reshape(-1, 2),
                               atol=0.02)  # fmt: skip
    assert np.abs(aug.transforms[0].params["maps"] - grid).max() > 3.0  # a warp a person can see


def test_reference_size_scales_sigma_and_shift_with_the_image() -> None:
    warp = ElasticWarp(**PUBLISHED, reference_size_px=224)
    assert warp.field_parameters((224, 224)) == pytest.approx((1e4, 10.0))
    amplitude, sigma = warp.field_parameters((128, 160))
    assert sigma == pytest.approx(10.0 * 128 / 224)
    assert warp.peak_shift_px((128, 160)) == pytest.approx(warp.peak_shift_px((224, 224)) * 128 / 224)
    once = ElasticWarp(n_samples=3, alpha=100.0, sigma=10.0, alpha_scaling="once")
    assert once.peak_shift_px((224, 224)) == pytest.approx(100.0 / (2 * math.pi * 100.0))
    with pytest.raises(ValueError, match="alpha_scaling"):
        ElasticWarp(alpha_scaling="twice")


@pytest.mark.parametrize("size", [224, 128])
def test_thousand_published_warps_are_exact_and_folded_landmarks_are_dropped(size: int) -> None:
    """1,000 warps with the published parameters (scaled to the image side): every landmark that comes back is
    within 0.1 px of the true inverse on the closed form and on the remap maps, and is the only place its pixel
    shows (a dense search finds no second solution inside the image); a landmark a fold shows twice or mirrored
    comes back as NaN and never elsewhere."""
    image = np.zeros((size, size, 3), np.uint8)
    rng = np.random.default_rng(size)
    dropped = kept = checked_folds = 0
    worst_closed = worst_maps = 0.0
    for i in range(1000):
        aug = build_augment(None, {**PUBLISHED, "p": 1.0, "reference_size_px": 224}, seed=i)
        lms = rng.uniform(0, size - 1, (8, 2)).astype(np.float32)
        out = aug(image=image, keypoints=lms, bboxes=[])
        got = np.asarray(out["keypoints"], np.float64)
        params = aug.transforms[0].params
        field, maps = params["field"], params["maps"]
        back = np.isfinite(got).all(axis=1)
        dropped += int((~back).sum())
        inside = back & (got >= 0).all(axis=1) & (got <= size - 1).all(axis=1)
        kept += int(inside.sum())
        if back.any():
            worst_closed = max(worst_closed, float(np.abs(got[back] + closed_form(field, got[back]) - lms[back]).max()))
        if inside.any():
            worst_maps = max(worst_maps, float(np.abs(sample_bilinear(maps, got[inside]) - lms[inside]).max()))
        if checked_folds < 60 and len(field.fold_nodes()[0]):  # brute force: no second copy in the image
            checked_folds += 1
            for k in np.flatnonzero(inside):
                assert solution_regions(field, lms[k], size) == 1, (i, k)
    assert worst_closed < 1e-3, worst_closed
    assert worst_maps < 0.1, worst_maps
    assert kept > 7000
    assert dropped < 0.05 * 8000  # folds are local: few landmarks sit on one


def test_one_to_one_proof_never_accepts_a_landmark_shown_twice_or_mirrored() -> None:
    """The cheap proof behind the fold check (``one_to_one_near``) is sound: wherever it says True, a brute-force
    search of every place a solution can be (within the largest possible shift of the landmark, image or not)
    finds exactly one, with ``det(I + J) > 0`` there; and it does say True for most published-recipe landmarks,
    while landmarks next to real folds, with several solutions, are left to the full check."""
    rng = np.random.default_rng(21)
    several = accepted = published = published_proven = 0
    for i in range(80):
        # The published recipe, then fields that fold often: fewer, stronger impulses, or more of them.
        n_samples, amplitude = [(3, 1e4), (1, 3e4), (2, 2.5e4), (6, 1e4)][i % 4]
        field = sample_elastic_field((SIZE, SIZE), n_samples, amplitude, 10.0, np.random.default_rng(100 + i))
        # Downstream of an impulse, where a strong one folds the map (pixels there show up to three times).
        j = rng.integers(0, n_samples, 2)
        shift = field.amplitudes[j] / (2 * math.pi * field.sigma**2)
        downstream = field.centres[j] + shift * rng.uniform(0.4, 1.0, (2, 1)) + rng.uniform(-3, 3, (2, 2))
        lms = np.concatenate([rng.uniform(0, SIZE - 1, (2, 2)), downstream])
        proven = field.one_to_one_near(lms)
        reach = float(np.hypot(*field.amplitudes.T).sum()) / (2 * math.pi * field.sigma**2)  # max |d| anywhere
        solved, converged = field.invert(lms)
        for k, lm in enumerate(lms):
            count = solutions_in_box(field, lm, tuple(lm - reach - 1), tuple(lm + reach + 1))
            several += count > 1
            if proven[k]:
                accepted += 1
                assert count == 1, (i, k)
                assert converged[k] and field.jacobian_det(solved[k : k + 1])[0] > 0
        if i % 4 == 0:  # the published recipe, landmarks anywhere: the proof alone settles most
            published += 2
            published_proven += int(proven[:2].sum())
    assert several >= 15  # the fields do fold, so the proof is tested where it could go wrong
    assert accepted > 150
    assert published_proven > 0.8 * published


def test_landmark_on_a_fold_becomes_nan_and_the_others_stay_exact() -> None:
    """One strong impulse folds the image around it: a landmark whose pixel shows three times there is dropped."""
    field = GaussianImpulseField(np.array([[100, 100]]), np.array([[30000.0, 0.0]]), 10.0, (200, 200))
    # x + d(x) along y = 100 rises to ~150 at x ~ 104, falls to ~126 at x ~ 122, then rises again: x = 135 is hit
    # three times; the other two targets lie where the map is one-to-one.
    targets = np.array([[135.0, 100.0], [30.0, 30.0], [170.0, 180.0]])
    solved, converged = field.invert(targets)
    assert converged.all()
    single = field.single_preimage(targets, solved)
    assert single.tolist() == [False, True, True]
    moved, checked = field.invert_and_check(targets)  # the one-pass form ElasticWarp uses agrees
    assert checked.tolist() == single.tolist()
    assert np.abs(moved + field.evaluate(moved)[0] - targets).max() < 1e-3
    # Brute force along y = 100: the folded target has three solutions inside the image.
    grid = np.linspace(0.0, 199.0, 200001)
    forward = grid + field.evaluate(np.stack([grid, np.full_like(grid, 100.0)], 1))[0][:, 0]
    assert len(np.flatnonzero(np.diff(np.sign(forward - 135.0)) != 0)) == 3


# ----------------------------------------------------------------------------------------------------------------
# Rotation
# ----------------------------------------------------------------------------------------------------------------


def test_thousand_rotations_are_exact_and_nothing_is_cut() -> None:
    rng = np.random.default_rng(11)
    image = np.zeros((SIZE, SIZE, 3), np.uint8)
    for i in range(1000):
        aug = build_augment({"limit_deg": 180.0, "p": 1.0}, None, seed=i)
        lms = rng.uniform(0, SIZE - 1, (8, 2))
        box = np.sort(rng.uniform(0, SIZE - 1, (2, 2)), axis=0).ravel() + [0, 0, 1, 1]  # (x1, y1, x2, y2)
        out = aug(image=image, keypoints=lms.astype(np.float32), bboxes=[box.tolist()])
        got = np.asarray(out["keypoints"], np.float64)
        theta = math.radians(aug.transforms[0].params["angle_deg"])
        rot = np.array([[math.cos(theta), math.sin(theta)], [-math.sin(theta), math.cos(theta)]])
        # A rigid rotation by theta: every landmark offset turns by the same matrix (float32 storage ~1e-4 px).
        np.testing.assert_allclose((got - got[0]), (lms - lms[0]) @ rot.T, atol=2e-4)
        # Nothing is cut: the image's pixel corners land on the new canvas, which is no larger than needed.
        h2, w2 = out["image"].shape[:2]
        offset = got[0] - rot @ lms[0]
        corners = np.array([[-0.5, -0.5], [SIZE - 0.5, -0.5], [SIZE - 0.5, SIZE - 0.5], [-0.5, SIZE - 0.5]])
        turned = corners @ rot.T + offset
        assert (turned >= -0.5 - 1e-6).all() and (turned[:, 0] <= w2 - 0.5 + 1e-6).all()
        assert (turned[:, 1] <= h2 - 0.5 + 1e-6).all()
        assert w2 <= np.ptp(turned[:, 0]) + 1 and h2 <= np.ptp(turned[:, 1]) + 1


def test_rotated_dot_lies_under_its_landmark_and_bbox_follows() -> None:
    lms = np.array([[60.3, 50.7], [150.2, 80.9], [100.5, 170.1]])
    image = blob_image((SIZE, 200), lms)
    box = [50.0, 40.0, 170.0, 190.0]
    for seed in range(5):
        aug = build_augment({"limit_deg": 180.0, "p": 1.0, "expand": True}, None, seed=seed)
        out = aug(image=image, keypoints=lms.astype(np.float32), bboxes=[box])
        got = np.asarray(out["keypoints"], np.float64)
        for k in range(len(lms)):
            assert np.linalg.norm(centroid_near(out["image"], got[k]) - got[k]) < 0.2
        m = aug.transforms[0].params["matrix"]
        corners = np.array([[50.0, 40.0, 1], [170.0, 40.0, 1], [170.0, 190.0, 1], [50.0, 190.0, 1]]) @ m.T
        np.testing.assert_allclose(out["bboxes"][0], [*corners.min(0), *corners.max(0)], atol=1e-3)


def test_rotation_is_about_the_bbox_centre_without_expand() -> None:
    box = [30.0, 40.0, 90.0, 120.0]
    centre = np.array([60.0, 80.0], np.float32)
    aug = build_augment({"limit_deg": 90.0, "p": 1.0, "expand": False}, None, seed=5)
    out = aug(image=np.zeros((150, 160, 3), np.uint8), keypoints=centre[None], bboxes=[box])
    assert out["image"].shape == (150, 160, 3)
    np.testing.assert_allclose(out["keypoints"][0], centre, atol=1e-4)
    m, shape = rotation_matrix(90.0, (79.5, 74.5), (150, 160), expand=True)
    assert shape == (160, 150)
    np.testing.assert_allclose(m[:, :2], [[0, 1], [-1, 0]], atol=1e-12)


# ----------------------------------------------------------------------------------------------------------------
# Rows are kept, seeds replay
# ----------------------------------------------------------------------------------------------------------------


def test_keypoints_leaving_the_image_are_kept_in_order() -> None:
    lms = np.array([[1.0, 1.0], [222.0, 1.0], [-20.0, 100.0], [112.0, 112.0], [300.0, 250.0]], np.float32)
    image = np.zeros((SIZE, SIZE, 3), np.uint8)
    rot = build_augment({"limit_deg": 45.0, "p": 1.0, "expand": False}, None, seed=0)
    for _ in range(10):
        out = rot(image=image, keypoints=lms, bboxes=[])
        got = np.asarray(out["keypoints"], np.float64)
        m = rot.transforms[0].params["matrix"]
        np.testing.assert_allclose(got, lms @ m[:, :2].T + m[:, 2], atol=1e-3)
    outside = ((got < 0) | (got > SIZE - 1)).any(axis=1)
    assert outside.any()  # some landmarks did leave, and were kept with their coordinates
    both = build_augment({"limit_deg": 45.0, "p": 1.0, "expand": False}, {**MANY, "p": 1.0, "alpha": 400.0}, seed=1)
    out = both(image=image, keypoints=lms, bboxes=[])
    assert np.asarray(out["keypoints"]).shape == (5, 2)
    moved = np.asarray(out["keypoints"], np.float64)
    m = both.transforms[0].params["matrix"]
    rotated = lms @ m[:, :2].T + m[:, 2]
    field = both.transforms[1].params["field"]
    assert np.abs(moved + field.evaluate(moved)[0] - rotated).max() < 1e-3


def test_same_seed_same_output_and_set_random_seed() -> None:
    lms = np.random.default_rng(0).uniform(20, 200, (8, 2)).astype(np.float32)
    image = (np.random.default_rng(1).random((SIZE, SIZE, 3)) * 255).astype(np.uint8)
    cfg_rot, cfg_el = {"limit_deg": 180.0, "p": 0.9}, {**MANY, "p": 1.0, "alpha": 400.0}

    def run(aug: object, n: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
        res = []
        for _ in range(n):
            out = aug(image=image, keypoints=lms, bboxes=[[10, 10, 200, 200]])  # type: ignore[operator]
            res.append((out["image"], np.asarray(out["keypoints"])))
        return res

    first, again = run(build_augment(cfg_rot, cfg_el, seed=42)), run(build_augment(cfg_rot, cfg_el, seed=42))
    other = run(build_augment(cfg_rot, cfg_el, seed=43))
    for (i1, k1), (i2, k2) in zip(first, again, strict=True):
        assert np.array_equal(i1, i2) and np.array_equal(k1, k2)
    assert any(not np.array_equal(k1, k3) for (_, k1), (_, k3) in zip(first, other, strict=True))
    reseeded = build_augment(cfg_rot, cfg_el, seed=7)
    run(reseeded, 2)
    reseeded.set_random_seed(42)
    for (i1, k1), (i2, k2) in zip(first, run(reseeded), strict=True):
        assert np.array_equal(i1, i2) and np.array_equal(k1, k2)


def test_masks_follow_the_image() -> None:
    mask = np.zeros((SIZE, SIZE), np.uint8)
    mask[50:150, 60:120] = 1
    image = np.repeat(mask[..., None] * 200, 3, axis=2)
    elastic = {**MANY, "p": 1.0, "alpha": 800.0}
    for cfg in ({"rotation": {"p": 1.0}, "elastic": None}, {"rotation": None, "elastic": elastic}):
        aug = build_augment(cfg["rotation"], cfg["elastic"], seed=0)
        out = aug(image=image, mask=mask, keypoints=np.zeros((0, 2), np.float32), bboxes=[])
        assert out["mask"].shape == out["image"].shape[:2]
        assert set(np.unique(out["mask"])) <= {0, 1}
        agree = (out["image"][..., 0] > 100) == (out["mask"] > 0)
        assert agree.mean() > 0.99


def test_bad_parameters_are_named() -> None:
    with pytest.raises(ValueError, match="sigma"):
        ElasticWarp(sigma=0)
    with pytest.raises(ValueError, match="n_samples"):
        ElasticWarp(n_samples=-3)
    with pytest.raises(ValueError, match="p must be"):
        RandomRotate(p=1.5)
    with pytest.raises(ValueError, match="elastic"):
        build_augment(None, {"alpah": 3.0})


def test_config_mappings_and_per_channel_border_values() -> None:
    """Hydra passes mappings and list values; a per-channel fill colours the uncovered canvas."""
    cfg = MappingProxyType({"limit_deg": 45.0, "p": 1.0, "border_value": [10, 20, 30]})
    aug = build_augment(cfg, None, seed=0)
    out = aug(image=np.full((100, 100, 3), 255, np.uint8), keypoints=np.zeros((0, 2), np.float32), bboxes=[])
    corner = out["image"][0, 0]
    if aug.transforms[0].params["angle_deg"] != 0:
        assert corner.tolist() == [10, 20, 30]
    with pytest.raises(ValueError, match="border_value"):
        RandomRotate(border_value="red")  # type: ignore[arg-type]
