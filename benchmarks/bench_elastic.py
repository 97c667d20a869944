"""Elastic warp with landmarks: ours against albumentations, the paper's method, and one bare cv2.remap.

For 224 x 224 and 640 x 480 images with 8 landmarks, prints the median time per image of

(a) ours: :func:`cml.data.transforms.sample_elastic_field`, its remap maps, ``cv2.remap`` (through
    :func:`cml.data.transforms.apply_maps`, which hands OpenCV the maps' two planes), the Newton landmark inversion
    and the fold check that drops a landmark a fold shows twice or mirrored (``invert_and_check``, what
    :class:`ElasticWarp` runs; also through ``A.Compose``, which adds albumentations' bookkeeping), with the
    published parameters (nS = 3, alpha applied twice);
(b) albumentations 2.0.8 ``ElasticTransform`` with keypoints, parameters matched as far as its API allows: the same
    ``alpha`` and ``sigma`` with ``noise_distribution="uniform"``, i.e. the paper's recipe with an impulse at every
    pixel (it has no nS), and its default ``keypoint_remapping_method="mask"`` (its "direct" method runs a Python
    loop over every pixel and takes seconds per image);
(c) the paper's method written out here: nS impulses, a full-image ``cv2.GaussianBlur`` of both impulse images
    multiplied by alpha,
    ``cv2.remap``, and the hash-table landmark lookup (dict from rounded integer source coordinate to landmark id,
    looked up for every output pixel's rounded map value; a landmark no pixel maps to is lost). The per-pixel loop
    is vectorised (``np.isin`` finds the pixels whose key is in the dict, then the loop runs over those in raster
    order, last match wins), which gives the same result as looping over all pixels, only faster;
(d) the floor: one ``cv2.remap`` of the image with ready maps.

Beside each time: the landmark error, i.e. how far the source of the returned position lies from the landmark on
that method's own field (median and max px over the kept landmarks), and the share of landmarks lost (dropped as
folded by ours; never matched by the paper's hash lookup or albumentations' mask). Timings interleave the methods in
every round so that load on the machine hits all of them alike; ratios are against (d) measured in the same rounds.

Run: ``.venv/bin/python benchmarks/bench_elastic.py`` (``make bench``).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import albumentations as A
import cv2
import numpy as np

from cml.data.transforms import ElasticWarp, apply_maps, sample_bilinear, sample_elastic_field

# The published recipe: nS = 3 impulses of alpha * U(-1, 1), blurred, multiplied by alpha again (peak alpha^2 / (2 pi
# sigma^2) = 15.9 px at the paper's best alpha = 100, sigma = 10).
ALPHA, SIGMA, N_SAMPLES = 100.0, 10.0, 3
AMPLITUDE = ALPHA**2
N_LANDMARKS = 8
SIZES = ((224, 224), (480, 640))  # (h, w)
ROUNDS = {(224, 224): 600, (480, 640): 200}
ERROR_ROUNDS = 60

Result = tuple[np.ndarray, np.ndarray, np.ndarray]  # (warped image, landmarks (K, 2), kept (K,) bool)


def closed_form(centres: np.ndarray, amplitudes: np.ndarray, pts: np.ndarray) -> np.ndarray:
    u = pts[:, None, :] - centres[None].astype(np.float64)
    return np.exp(-(u**2).sum(-1) / (2 * SIGMA**2)) / (2 * np.pi * SIGMA**2) @ amplitudes


# --------------------------------------------------------------------------------------------------------------------
# The four methods; each returns (image, landmarks, kept) and stashes what the error check needs in `last`.
# --------------------------------------------------------------------------------------------------------------------


def ours(image: np.ndarray, lms: np.ndarray, rng: np.random.Generator, last: dict[str, object]) -> Result:
    field = sample_elastic_field(image.shape[:2], N_SAMPLES, AMPLITUDE, SIGMA, rng)
    warped = apply_maps(image, field.remap_maps(), cv2.INTER_LINEAR, cv2.BORDER_REFLECT_101)
    moved, kept = field.invert_and_check(lms)  # a landmark a fold shows twice or mirrored is dropped, not misplaced
    last["field"] = field
    return warped, moved, kept


def make_ours_compose(seed: int) -> Callable[[np.ndarray, np.ndarray, np.random.Generator, dict[str, object]], Result]:
    aug = A.Compose(
        [ElasticWarp(N_SAMPLES, ALPHA, SIGMA, p=1.0)],
        keypoint_params=A.KeypointParams(format="xy", remove_invisible=False),
        seed=seed,
    )

    def run(image: np.ndarray, lms: np.ndarray, rng: np.random.Generator, last: dict[str, object]) -> Result:
        out = aug(image=image, keypoints=lms)
        last["field"] = aug.transforms[0].params["field"]
        moved = np.asarray(out["keypoints"], np.float64)
        return out["image"], moved, np.isfinite(moved).all(axis=1)

    return run


def make_albumentations(
    seed: int,
) -> Callable[[np.ndarray, np.ndarray, np.random.Generator, dict[str, object]], Result]:
    elastic = A.ElasticTransform(alpha=ALPHA, sigma=SIGMA, noise_distribution="uniform", p=1.0)
    aug = A.Compose(
        [elastic],
        keypoint_params=A.KeypointParams(format="xy", remove_invisible=False, label_fields=["ids"]),
        seed=seed,
    )

    def run(image: np.ndarray, lms: np.ndarray, rng: np.random.Generator, last: dict[str, object]) -> Result:
        out = aug(image=image, keypoints=lms, ids=list(range(len(lms))))
        moved = np.full((len(lms), 2), np.nan)
        kept = np.zeros(len(lms), bool)
        for (x, y), i in zip(np.asarray(out["keypoints"]).reshape(-1, 2), out["ids"], strict=True):
            moved[int(i)], kept[int(i)] = (x, y), True
        last["maps"] = np.stack([elastic.params["map_x"], elastic.params["map_y"]], -1)
        return out["image"], moved, kept

    return run


def paper(image: np.ndarray, lms: np.ndarray, rng: np.random.Generator, last: dict[str, object]) -> Result:
    h, w = image.shape[:2]
    impulses = np.zeros((2, h, w), np.float32)
    xs, ys = rng.integers(0, w, N_SAMPLES), rng.integers(0, h, N_SAMPLES)
    impulses[:, ys, xs] = rng.uniform(-ALPHA, ALPHA, (2, N_SAMPLES))
    dx = ALPHA * cv2.GaussianBlur(impulses[0], (0, 0), SIGMA)  # the published code multiplies by alpha again
    dy = ALPHA * cv2.GaussianBlur(impulses[1], (0, 0), SIGMA)
    grid_x, grid_y = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    map_x, map_y = grid_x + dx, grid_y + dy
    warped = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    # Hash table: rounded integer source coordinate -> landmark id; every output pixel looks its source up.
    table = {(int(round(x)), int(round(y))): k for k, (x, y) in enumerate(lms)}
    keys = np.rint(map_y).astype(np.int64) * (w + 1) + np.rint(map_x).astype(np.int64)
    wanted = np.array([y * (w + 1) + x for x, y in table])
    moved = np.full((len(lms), 2), np.nan)
    kept = np.zeros(len(lms), bool)
    for pix in np.flatnonzero(np.isin(keys, wanted)):  # raster order, as the per-pixel loop would visit them
        qy, qx = divmod(int(pix), w)
        # The integer key is a prefilter only: a source outside the image can share a key with a landmark's.
        k = table.get((int(round(float(map_x[qy, qx]))), int(round(float(map_y[qy, qx])))))
        if k is not None:
            moved[k], kept[k] = (qx, qy), True
    last["maps"] = np.stack([map_x, map_y], -1)
    return warped, moved, kept


def make_floor(
    shape: tuple[int, int],
) -> Callable[[np.ndarray, np.ndarray, np.random.Generator, dict[str, object]], Result]:
    field = sample_elastic_field(shape, N_SAMPLES, AMPLITUDE, SIGMA, np.random.default_rng(0))
    ready = np.ascontiguousarray(field.remap_maps())

    def run(image: np.ndarray, lms: np.ndarray, rng: np.random.Generator, last: dict[str, object]) -> Result:
        warped = cv2.remap(image, ready, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
        return warped, lms, np.ones(len(lms), bool)

    return run


# --------------------------------------------------------------------------------------------------------------------


def landmark_errors(
    name: str, lms: np.ndarray, moved: np.ndarray, kept: np.ndarray, last: dict[str, object]
) -> np.ndarray:
    """Per kept landmark, how far (px) the source of its returned position lies from where it started: the
    residual ``|p + d(p) - L|`` on the method's own field (float64 closed form, or its remap maps)."""
    p = moved[kept]
    if "field" in last:
        field = last["field"]
        source = p + closed_form(field.centres, field.amplitudes, p)  # type: ignore[attr-defined]
    elif "maps" in last:
        source = sample_bilinear(last["maps"], p)  # type: ignore[arg-type]
    else:
        return np.zeros(0)
    return np.linalg.norm(source - lms[kept], axis=1)


def main() -> None:
    print(
        f"alpha={ALPHA} (applied twice), sigma={SIGMA}, nS={N_SAMPLES} (ours, paper), {N_LANDMARKS} landmarks, "
        f"cv2 threads {cv2.getNumThreads()}\n"
    )
    print("| image (w x h) | method | median ms / image | x floor | landmark err median px | max px | lost % |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for h, w in SIZES:
        rng = np.random.default_rng(h * w)
        image = (rng.random((h, w, 3)) * 255).astype(np.uint8)
        methods: dict[str, Callable[[np.ndarray, np.ndarray, np.random.Generator, dict[str, object]], Result]] = {
            "(a) ours, with landmarks": ours,
            "(a') ours through A.Compose": make_ours_compose(1),
            "(b) albumentations ElasticTransform": make_albumentations(2),
            "(c) paper: full blur + hash lookup": paper,
            "(d) floor: one cv2.remap": make_floor((h, w)),
        }
        times: dict[str, list[float]] = {name: [] for name in methods}
        errors: dict[str, list[np.ndarray]] = {name: [] for name in methods}
        lost = {name: [0, 0] for name in methods}
        for r in range(ROUNDS[(h, w)]):
            lms = rng.uniform([10, 10], [w - 11, h - 11], (N_LANDMARKS, 2)).astype(np.float32)
            for name, fn in methods.items():
                last: dict[str, object] = {}
                t0 = time.perf_counter()
                _, moved, kept = fn(image, lms, rng, last)
                times[name].append(time.perf_counter() - t0)
                if r < ERROR_ROUNDS and not name.startswith("(d)"):
                    errors[name].append(landmark_errors(name, lms.astype(np.float64), moved, kept, last))
                    lost[name][0] += int((~kept).sum())
                    lost[name][1] += len(kept)
        floor = float(np.median(times["(d) floor: one cv2.remap"]))
        for name in methods:
            med = float(np.median(times[name]))
            if name.startswith("(d)"):
                err = "—"
                row = f"| {w} x {h} | {name} | {med * 1e3:.3f} | 1.00 | {err} | {err} | {err} |"
            else:
                e = np.concatenate(errors[name]) if errors[name] else np.zeros(0)
                lost_pct = 100.0 * lost[name][0] / max(lost[name][1], 1)
                e_med = f"{np.median(e):.2e}" if e.size else "n/a"
                e_max = f"{e.max():.2e}" if e.size else "n/a"
                row = (
                    f"| {w} x {h} | {name} | {med * 1e3:.3f} | {med / floor:.2f} | {e_med} | {e_max} | {lost_pct:.1f} |"
                )
            print(row)
    print(
        f"\nmedians over {ROUNDS[SIZES[0]]} (224 x 224) and {ROUNDS[SIZES[1]]} (640 x 480) interleaved rounds; "
        f"landmark errors over the first {ERROR_ROUNDS} rounds."
    )


if __name__ == "__main__":
    main()
