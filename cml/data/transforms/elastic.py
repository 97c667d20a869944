"""The paper's elastic warp with landmarks carried exactly: closed-form impulse field, remap maps, Newton inversion.

An albumentations-2.0.8 ``DualTransform`` (compose it with :func:`cml.data.transforms.build_augment`). It never
drops or reorders keypoints: a landmark that leaves the image keeps its (outside) coordinates and the caller marks it
invisible. Landmark ids and visibility stay with the caller, who passes the (K, 2) landmarks in slot order.

Coordinates follow OpenCV: pixel ``(i, j)`` has its centre at ``x = j, y = i``; keypoints and bbox corners are in
the same frame. All random draws use the transform's own streams (``self.py_random``, ``self.random_generator``),
so ``A.Compose(..., seed=s)`` and ``Compose.set_random_seed(s)`` reproduce a run.
"""

from __future__ import annotations

import math
import warnings
from functools import lru_cache
from typing import Any

import cv2
import numpy as np
from albumentations.core.transforms_interface import DualTransform

from cml.data.transforms._checks import _border_value, _positive, _probability

#: Expected worst-case error (px) of the bilinearly up-sampled remap maps against the closed-form field;
#: the node spacing of :meth:`GaussianImpulseField.remap_maps` is chosen from it.
MAP_TOLERANCE_PX = 0.05
#: Newton stops when ``|p + d(p) - L| < SOLVE_TOLERANCE_PX`` for every landmark.
SOLVE_TOLERANCE_PX = 1e-4
_MAX_NEWTON_ITERATIONS = 30
#: Signs and offsets that turn the four Jacobian sums into the adjugate of ``I + J`` (see ``_newton_few``).
_ADJ_SIGN = np.array([-2.0, 2.0, 2.0, -2.0])
_ADJ_ONE = np.array([1.0, 0.0, 0.0, 1.0])
#: Up to this many impulses the remap maps are exact at every pixel (see ``remap_maps``) and Newton solves all
#: landmarks at once in float64 (``_newton_few``).
FEW_IMPULSES = 32


#: OpenBLAS runs a matrix product on several threads above 2^18 multiply-adds; on a loaded machine those threads wait
#: for a busy core (measured: 1.6 to 6 ms instead of 0.27 ms for the 640 x 480 maps), so the maps are built in row
#: blocks below that size, each on the calling thread.
_BLAS_SINGLE_THREAD_MACS = 1 << 18


@lru_cache(maxsize=8)
def _identity_factors(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Read-only float32 ``(2 h, 2)`` and ``(2, w)`` factors whose product is the identity map: ``x`` then ``y``.

    ``left @ right`` is ``(2 h, w)``: the first ``h`` rows hold each pixel's ``x``, the last ``h`` its ``y``.
    """
    left = np.zeros((2 * h, 2), np.float32)
    left[:h, 0] = 1.0
    left[h:, 1] = np.arange(h, dtype=np.float32)
    right = np.ones((2, w), np.float32)
    right[0] = np.arange(w, dtype=np.float32)
    left.setflags(write=False)
    right.setflags(write=False)
    return left, right


@lru_cache(maxsize=16)
def _gauss_rows(n_pixels: int, sigma: float) -> np.ndarray:
    """Read-only ``(n_pixels, n_pixels)`` float32 view whose row ``c`` is ``exp(-(x - c)^2 / (2 sigma^2))`` at the
    pixels ``x``: the 1-D Gaussian of an impulse at integer position ``c``, peak 1, all rows windows of one vector.

    Entries below ``1e-14`` (beyond ~8 sigma) are 0: a pixel there moves by less than ``1e-14`` of the impulse's
    peak shift, and as float32 products such entries would be denormals, which slow a matrix product 100-fold.
    """
    u = np.arange(1 - n_pixels, n_pixels, dtype=np.float64)
    g = np.exp(-0.5 * (u / sigma) ** 2)
    g[g < 1e-14] = 0.0
    rows = np.lib.stride_tricks.sliding_window_view(g.astype(np.float32), n_pixels)[::-1]
    rows.setflags(write=False)
    return rows


@lru_cache(maxsize=64)
def _gauss_table(n_pixels: int, n_nodes: int, step: int, first_node: float, sigma: float) -> np.ndarray:
    """(n_pixels, n_nodes) float32 ``g(node_k - c)`` for every integer impulse position ``c``, 1-D unit integral."""
    nodes = first_node + step * np.arange(n_nodes, dtype=np.float64)
    u = nodes[None, :] - np.arange(n_pixels, dtype=np.float64)[:, None]
    table = np.exp(-0.5 * (u / sigma) ** 2) / (math.sqrt(2 * math.pi) * sigma)
    # Entries below 1e-20 (|u| > 9.4 sigma) would become float32 denormals once multiplied by small amplitudes, which
    # slows every later product down 100-fold; dropping them changes the
    # field by less than 1e-18 px.
    table[table < 1e-20] = 0.0
    table = table.astype(np.float32)
    table.setflags(write=False)
    return table


def _node_layout(n_pixels: int, step: int) -> tuple[int, int, float]:
    """Coarse nodes for ``cv2.resize`` by ``step``: ``(n_nodes, crop_offset, first_node_position)``.

    ``cv2.resize`` (INTER_LINEAR, integer factor) puts source node ``k`` at destination ``(k + 0.5) step - 0.5``;
    cropping the destination at ``crop_offset`` puts node 0 at or before pixel 0 and the last node at or after pixel
    ``n_pixels - 1``, so no pixel is extrapolated (clamped) by ``cv2.resize``.
    """
    offset = step // 2  # >= (step - 1) / 2
    first = 0.5 * step - 0.5 - offset
    n_nodes = int(math.ceil((n_pixels - 1 - first) / step)) + 1
    return n_nodes, offset, first


class GaussianImpulseField:
    """The paper's displacement field in closed form: ``d(p) = sum_i a_i G_sigma(p - c_i)``.

    ``G_sigma`` is the unit-integral 2-D Gaussian ``exp(-|u|^2 / (2 sigma^2)) / (2 pi sigma^2)``, i.e. exactly what
    convolving the impulse images with a normalised Gaussian kernel (``cv2.GaussianBlur``) gives, without truncation
    and without border reflection. It is separable, ``G(u) = g(u_x) g(u_y)``, which the grid evaluation exploits.

    Args:
        centres: (N, 2) int ``(x, y)`` impulse positions (pixels; repeats add up).
        amplitudes: (N, 2) float ``(a_x, a_y)`` impulse displacements in pixels (before smoothing).
        sigma: Gaussian width in pixels.
        shape: image ``(h, w)``.
    """

    def __init__(self, centres: np.ndarray, amplitudes: np.ndarray, sigma: float, shape: tuple[int, int]) -> None:
        self.centres = np.asarray(centres, np.int64).reshape(-1, 2)
        self.amplitudes = np.asarray(amplitudes, np.float64).reshape(-1, 2)
        if len(self.centres) != len(self.amplitudes):
            raise ValueError(f"GaussianImpulseField: {len(self.centres)} centres but {len(self.amplitudes)} amplitudes")
        self.sigma = _positive("sigma", sigma)
        self.shape = (int(shape[0]), int(shape[1]))
        self._folds: tuple[np.ndarray, float] | None = None

    # -- evaluation ---------------------------------------------------------------------------------------------
    def evaluate(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Field and Jacobian at arbitrary points, summed over all N impulses.

        Args:
            points: (K, 2) float ``(x, y)`` pixels.

        Returns:
            ``(d (K, 2) float64, jac (K, 2, 2) float64)`` with ``jac[k, i, j] = d d_i / d x_j``.
        """
        p = np.asarray(points, np.float64).reshape(-1, 2)
        return _field_at(p, *self._all_impulses(), self.sigma)

    def _all_impulses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All impulses in :func:`_field_at`'s scaled float32 form: ``cx, cy`` (1, N), ``amp`` (1, N, 2)."""
        c = self.centres.T.astype(np.float32) * np.float32(1.0 / (math.sqrt(2.0) * self.sigma))
        amp = self.amplitudes.astype(np.float32) * np.float32(1.0 / (2.0 * math.pi * self.sigma**2))
        return c[0:1], c[1:2], amp[None]

    def _near(self, points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per point, the impulses within ``radius`` (Chebyshev) in :func:`_field_at`'s form, (K, M), zero-padded."""
        c = self.centres
        inside = (np.abs(c[None, :, 0] - points[:, 0:1]) <= radius) & (np.abs(c[None, :, 1] - points[:, 1:2]) <= radius)
        counts = inside.sum(axis=1)
        width = max(int(counts.max()), 1)
        rows, cols = np.nonzero(inside)
        slot = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)
        sx, sy, samp = self._all_impulses()
        cx, cy = np.zeros((len(points), width), np.float32), np.zeros((len(points), width), np.float32)
        amp = np.zeros((len(points), width, 2), np.float32)
        cx[rows, slot], cy[rows, slot], amp[rows, slot] = sx[0, cols], sy[0, cols], samp[0, cols]
        return cx, cy, amp

    def grid_step(self) -> int:
        """Node spacing (px) of the coarse grid whose bilinear up-sampling stays within :data:`MAP_TOLERANCE_PX`.

        Linear interpolation with spacing ``s`` errs by at most ``s^2 / 8 max|d''|``. For impulses at uniform random
        positions ``d_xx`` has standard deviation ``sqrt(sum a^2 / (h w) * 3 / (16 pi sigma^6))``; taking 5 standard
        deviations as the maximum gives ``s``, capped to ``[1, sigma]``.
        """
        h, w = self.shape
        energy = float(np.einsum("ij,ij->j", self.amplitudes, self.amplitudes).max()) if len(self.amplitudes) else 0.0
        std_dxx = math.sqrt(energy / (h * w) * 3.0 / (16.0 * math.pi * self.sigma**6))
        if std_dxx == 0.0:
            return max(1, int(self.sigma))
        step = int(math.sqrt(8.0 * MAP_TOLERANCE_PX / (5.0 * std_dxx)))
        return int(min(max(step, 1), max(1, self.sigma)))

    def remap_maps(self, step: int | None = None) -> np.ndarray:
        """(h, w, 2) float32 absolute ``cv2.remap`` map ``p + d(p)`` (channel 0 x, 1 y).

        The field is evaluated exactly (closed form, all N impulses) on nodes every ``step`` pixels (default
        :meth:`grid_step`), using separability: ``D_c = (Ty[c_y] * a_c)^T @ Tx[c_x]`` for ``c`` in x, y, where
        ``Tx`` (w, nx) and ``Ty`` (h, ny) are cached 1-D Gaussian tables over the integer impulse positions: one
        ``(2 ny, N) @ (N, nx)`` matrix product. The absolute map at the nodes is then up-sampled bilinearly by
        ``cv2.resize``, which reproduces the identity part exactly, so the cost is far below a full-image blur.

        With few impulses (at most :data:`FEW_IMPULSES`, e.g. the published nS = 3) and no ``step`` given, the map is
        instead exact at every pixel, one small-rank matrix product (:meth:`_separable_maps`), so no bilinear
        error; it comes back as an ``(h, w, 2)`` view of two contiguous planes, which :func:`apply_maps` passes to
        ``cv2.remap`` as its two float32 maps without copying.
        """
        h, w = self.shape
        if step is None and 0 < len(self.centres) <= FEW_IMPULSES:
            return self._separable_maps()
        s = self.grid_step() if step is None else int(step)
        if s < 1:
            raise ValueError(f"GaussianImpulseField.remap_maps: step must be >= 1, got {step}")
        nx, off_x, x0 = _node_layout(w, s)
        ny, off_y, y0 = _node_layout(h, s)
        coarse = np.empty((ny, nx, 2), np.float32)
        coarse[..., 0] = (x0 + s * np.arange(nx, dtype=np.float32))[None, :]
        coarse[..., 1] = (y0 + s * np.arange(ny, dtype=np.float32))[:, None]
        if len(self.centres):
            tx = _gauss_table(w, nx, s, x0, self.sigma)  # (w, nx)
            ty = _gauss_table(h, ny, s, y0, self.sigma)  # (h, ny)
            a = self.amplitudes.astype(np.float32)
            gy = ty[self.centres[:, 1]]  # (N, ny): row gathers are the fast ones
            left_t = np.empty((len(a), 2 * ny), np.float32)  # [Ty[c_y] * a_x, Ty[c_y] * a_y]
            np.multiply(gy, a[:, 0:1], out=left_t[:, :ny])
            np.multiply(gy, a[:, 1:2], out=left_t[:, ny:])
            nodes = left_t.T @ tx[self.centres[:, 0]]  # (2 ny, nx); BLAS takes the transpose without a copy
            coarse[..., 0] += nodes[:ny]
            coarse[..., 1] += nodes[ny:]
        if s == 1:
            return coarse
        fine = cv2.resize(coarse, (nx * s, ny * s), interpolation=cv2.INTER_LINEAR)
        return fine[off_y : off_y + h, off_x : off_x + w]

    def _separable_maps(self) -> np.ndarray:
        """The exact per-pixel map as one matrix product ``(2 h, N + 2) @ (N + 2, w)``, both halves at once.

        Impulse ``i`` adds ``a_i G(y - c_iy) G(x - c_ix)`` to every pixel, ``G`` the 1-D Gaussian: an outer product
        of two rows of :func:`_gauss_rows` (times ``a_i / (2 pi sigma^2)``). Stacking the N products with the two of
        the identity map (``x = 1 * x``, ``y = y * 1``, :func:`_identity_factors`) gives map_x in the first ``h``
        rows and map_y in the last ``h``. Returns an ``(h, w, 2)`` view of the two planes (``maps[..., 0]`` and
        ``maps[..., 1]`` are contiguous).
        """
        h, w = self.shape
        n = len(self.centres)
        id_left, id_right = _identity_factors(h, w)
        amp = self.amplitudes * (1.0 / (2.0 * math.pi * self.sigma**2))
        gy = np.take(_gauss_rows(h, self.sigma), self.centres[:, 1], axis=0).T  # (h, N)
        left = np.empty((2 * h, n + 2), np.float32)
        left[:, :2] = id_left
        np.multiply(gy, amp[:, 0], out=left[:h, 2:], casting="same_kind")
        np.multiply(gy, amp[:, 1], out=left[h:, 2:], casting="same_kind")
        right = np.empty((n + 2, w), np.float32)
        right[:2] = id_right
        np.take(_gauss_rows(w, self.sigma), self.centres[:, 0], axis=0, out=right[2:])
        planes = np.empty((2 * h, w), np.float32)
        rows = max(1, _BLAS_SINGLE_THREAD_MACS // ((n + 2) * w))
        for start in range(0, 2 * h, rows):
            np.matmul(left[start : start + rows], right, out=planes[start : start + rows])
        return planes.reshape(2, h, w).transpose(1, 2, 0)

    # -- inversion ----------------------------------------------------------------------------------------------
    def invert(self, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Solve ``p + d(p) = L`` for every target ``L``: where each input point lands in the warped image.

        Newton's method with the analytic Jacobian, started at ``p = L``; where ``I + J`` is near-singular a damped
        fixed-point step ``p <- p - (p + d(p) - L) / 2`` replaces the Newton step, and no step is longer than
        ``2 sigma``. Convergence means ``|p + d(p) - L| < SOLVE_TOLERANCE_PX``, evaluated, or certified after a
        pure Newton step by the Taylor bound of :meth:`_hessian_bound`. With many impulses (N > 3000) on a large
        image the first pass sums only the impulses within ``8 sigma`` of ``L``: farther ones change the field by
        less than ``1e-8`` of an impulse peak each while ``|p - L| <= 2 sigma``. Points that have not converged,
        moved farther than ``2 sigma``, or lie on a fold (``det(I + J) <= 0``: the map is not one-to-one there and
        other solutions exist) are solved again over all impulses from ``p = L`` and ``p = L - d(L)``; of the
        converged solutions the one nearest ``L`` is kept. Should both fail, Newton restarts from the best points
        of a grid search over every place a solution can be (:meth:`_search`), again keeping the converged
        solution nearest ``L``. A point that still misses the tolerance keeps its lowest-residual iterate and a
        ``RuntimeWarning`` says so. With few impulses (at most :data:`FEW_IMPULSES`, e.g. the published nS = 3) the
        first pass is :meth:`_newton_few`, which solves all targets at once, typically in two field evaluations.
        For fields with ``|J| < 1`` everywhere (the map is then a bijection) the first pass converges.

        Args:
            targets: (K, 2) float ``(x, y)`` input-image points (inside or outside the image).

        Returns:
            ``(points (K, 2) float64, converged (K,) bool)``.
        """
        lm = np.asarray(targets, np.float64).reshape(-1, 2)
        p, res, _ = self._solve(lm)
        converged = res < SOLVE_TOLERANCE_PX
        if not np.all(converged):
            self._warn_unconverged(res)
        return p, converged

    def invert_and_check(self, targets: np.ndarray, n_checked: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`invert`, then :meth:`single_preimage` of the first ``n_checked`` targets (default all), sharing
        the work: the residuals come from the solve, and :meth:`one_to_one_near` settles most targets without
        evaluating the field again. The remaining targets (e.g. a bbox outline) are only inverted.

        Returns:
            ``(points (K, 2) float64, single (n_checked,) bool)``: ``single`` as :meth:`single_preimage` gives it.
        """
        lm = np.asarray(targets, np.float64).reshape(-1, 2)
        n = len(lm) if n_checked is None else int(n_checked)
        p, res, all_solved = self._solve(lm)
        if not all_solved and not np.all(res < SOLVE_TOLERANCE_PX):
            self._warn_unconverged(res)
        if n == 0 or len(self.centres) == 0:
            return p, np.ones(n, bool)
        proven = self.one_to_one_near(lm[:n])
        if all_solved:  # every solution converged: the proof alone settles the targets it covers
            if proven.all():
                return p, proven
            candidates = np.ones(n, bool)
        else:
            candidates = np.isfinite(p[:n]).all(axis=1) & (res[:n] < 10 * SOLVE_TOLERANCE_PX)
        return p, self._only_preimage(lm[:n], p[:n], candidates, proven)

    def _warn_unconverged(self, res: np.ndarray) -> None:
        warnings.warn(
            f"ElasticWarp: {int((res >= SOLVE_TOLERANCE_PX).sum())} landmark(s) did not converge (worst residual "
            f"{float(res.max()):.3g} px, sigma={self.sigma}); kept the lowest-residual estimate",
            RuntimeWarning,
            stacklevel=4,
        )

    def _solve(self, lm: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """:meth:`invert` without the warning: ``(points (K, 2), residual bound (K,) px, all solved at once)``; the
        flag is True when :meth:`_newton_few` solved every target (so every residual is below the tolerance)."""
        if len(lm) == 0 or len(self.centres) == 0:
            return lm.copy(), np.zeros(len(lm)), True
        if len(self.centres) <= FEW_IMPULSES:
            p, res, det, ok = self._newton_few(lm)
            if ok.all():
                return p, res, True
            full = self._all_impulses()
            p[~ok], res[~ok], det[~ok] = self._newton(lm[~ok], lm[~ok].copy(), full)
        else:
            h, w = self.shape
            radius = 8.0 * self.sigma
            # Neighbour lists pay off only for many impulses spread over an image much larger than the 16 sigma
            # window.
            local = self._near(lm, radius) if len(self.centres) > 3000 and (2 * radius) ** 2 < 0.25 * h * w else None
            full = self._all_impulses()
            if local is None:
                p, res, det, ok = self._quick_newton(lm, full)
                if not np.all(ok):
                    p[~ok], res[~ok], det[~ok] = self._newton(lm[~ok], lm[~ok].copy(), full)
            else:
                p, res, det = self._newton(lm, lm.copy(), local)
        retry = (res >= SOLVE_TOLERANCE_PX) | (det <= 0) | (np.abs(p - lm).max(axis=1) > 2 * self.sigma)
        if np.any(retry):
            which = np.flatnonzero(retry)
            sub = lm[which]
            d0, _ = self.evaluate(sub)
            p2, res2, _ = self._newton(sub, sub - d0, full)
            p1, res1, _ = self._newton(sub, sub.copy(), full)
            ok1, ok2 = res1 < SOLVE_TOLERANCE_PX, res2 < SOLVE_TOLERANCE_PX
            near2 = np.linalg.norm(p2 - sub, axis=1) < np.linalg.norm(p1 - sub, axis=1)
            take2 = (ok2 & ~ok1) | (ok2 & ok1 & near2) | (~ok1 & ~ok2 & (res2 < res1))
            p[which] = np.where(take2[:, None], p2, p1)
            res[which] = np.where(take2, res2, res1)
        for i in np.flatnonzero(res >= SOLVE_TOLERANCE_PX):
            p[i], res[i] = self._search(lm[i], p[i], res[i])
        return p, res, False

    def jacobian_det(self, points: np.ndarray) -> np.ndarray:
        """(K,) ``det(I + J)`` of the map ``p -> p + d(p)`` at ``points (K, 2)``; <= 0 means folded there."""
        _, jac = self.evaluate(points)
        return (1.0 + jac[:, 0, 0]) * (1.0 + jac[:, 1, 1]) - jac[:, 0, 1] * jac[:, 1, 0]

    def fold_nodes(self) -> tuple[np.ndarray, float]:
        """Where the map may fail to be one-to-one: ``(nodes (M, 2) px, largest |d| on the grid px)``.

        The map ``f(p) = p + d(p)`` is one-to-one on any convex set where the symmetric part of ``I + J`` is
        positive definite (then ``(q - p) . (f(q) - f(p)) > 0`` for ``q != p``). The smallest eigenvalue of that
        symmetric part is evaluated on a grid of spacing ``sigma / 2`` over the image and every node below 0.1 is
        returned (the margin covers what lies between nodes: the Jacobian varies on the scale sigma). A cheap bound
        comes first: every entry of ``J`` is at most ``S_c e^{-1/2} / (2 pi sigma^3)`` (``S_c`` the summed
        amplitudes of component c), and with a Frobenius norm below 1 nothing can fold. Cached per field.
        """
        if self._folds is not None:
            return self._folds
        nodes, d_max = np.zeros((0, 2)), 0.0
        sx, sy = np.abs(self.amplitudes).sum(axis=0).tolist() if len(self.centres) else (0.0, 0.0)
        entry = math.exp(-0.5) / (2.0 * math.pi * self.sigma**3)
        if math.sqrt(2.0) * math.hypot(sx, sy) * entry >= 1.0:
            h, w = self.shape
            step = max(self.sigma / 2.0, 0.5)
            xs, ys = np.arange(0.0, w, step), np.arange(0.0, h, step)
            # Separable: G_i(x, y) = gx_i(x) gy_i(y) / (2 pi sigma^2); each field or Jacobian entry on the grid is
            # one (ny, N) @ (N, nx) product of 1-D tables and their derivatives.
            ux = xs[:, None] - self.centres[None, :, 0]
            uy = ys[:, None] - self.centres[None, :, 1]
            gx, gy = np.exp(-0.5 * (ux / self.sigma) ** 2), np.exp(-0.5 * (uy / self.sigma) ** 2)
            dgx, dgy = -ux / self.sigma**2 * gx, -uy / self.sigma**2 * gy
            amp = self.amplitudes / (2.0 * math.pi * self.sigma**2)
            a = 1.0 + (gy * amp[:, 0]) @ dgx.T  # 1 + d d_x / dx
            c = 1.0 + (dgy * amp[:, 1]) @ gx.T  # 1 + d d_y / dy
            b = 0.5 * ((dgy * amp[:, 0]) @ gx.T + (gy * amp[:, 1]) @ dgx.T)  # symmetric part, off-diagonal
            lam_min = 0.5 * (a + c) - np.hypot(0.5 * (a - c), b)
            iy, ix = np.nonzero(lam_min < 0.1)
            nodes = np.stack([xs[ix], ys[iy]], 1)
            d_max = float(np.hypot((gy * amp[:, 0]) @ gx.T, (gy * amp[:, 1]) @ gx.T).max())
        self._folds = (nodes, d_max)
        return self._folds

    def single_preimage(self, targets: np.ndarray, solved: np.ndarray) -> np.ndarray:
        """(K,) bool: ``solved[k]`` (from :meth:`invert`) is the only solution of ``p + d(p) = targets[k]`` inside
        the image and the map is not mirrored there, i.e. the landmark shows exactly once, the right way round.

        False also where :meth:`invert` did not converge. Most targets are settled by the proof of
        :meth:`one_to_one_near`. For the others: another solution ``q`` lies within ``|d(p)| + |d(q)|`` of ``p``;
        if no :meth:`fold_nodes` node is that close, the map is one-to-one on that disc and ``p`` is unique.
        Otherwise every solution is searched for (a grid over the reachable disc, then Newton).
        """
        lm = np.asarray(targets, np.float64).reshape(-1, 2)
        p = np.asarray(solved, np.float64).reshape(-1, 2)
        if len(lm) == 0 or len(self.centres) == 0:
            return np.ones(len(lm), bool)
        d, _ = self.evaluate(p)
        candidates = np.isfinite(p).all(axis=1) & (np.hypot(*(p + d - lm).T) < 10 * SOLVE_TOLERANCE_PX)
        return self._only_preimage(lm, p, candidates)

    def one_to_one_near(self, targets: np.ndarray) -> np.ndarray:
        """(K,) bool, a proof where True: ``p + d(p) = L`` has exactly one solution in the whole plane, and the map
        is not mirrored there (``det(I + J) > 0``). Cheap: a few (K, N) array operations, no grid.

        Every solution ``q`` lies in the disc of radius ``R`` about ``L``, because ``|q - L| = |d(q)|``, for any
        ``R`` at least the largest ``|d|`` on that disc. ``R_0 = sum_i |a_i| G(0)`` bounds ``|d|`` everywhere, and
        ``R_{j+1} = sum_i |a_i| G(max(0, |L - c_i| - R_j))`` bounds it on the disc of radius ``R_j``, so each
        ``R_j`` is valid (``G`` the unit-integral Gaussian, a function of the distance here). On the disc the
        symmetric part of ``I + J`` has its smallest eigenvalue at least ``1 - sum_i |a_i| max |grad G(p - c_i)|``
        (Weyl; ``J = sum_i a_i grad G_i^T``), and ``|grad G(u)| = |u| exp(-|u|^2 / (2 sigma^2)) / (2 pi sigma^4)``
        rises up to ``|u| = sigma`` and falls after, so its largest value over the ring of radii ``|L - c_i| -+ R``
        is at the radius nearest ``sigma``. If that eigenvalue bound is positive, ``(q - p) . (f(q) - f(p)) > 0``
        for any two points of the disc (integrate along the segment), so ``f(p) = p + d(p)`` is one-to-one there,
        and ``det(I + J) > 0``. A False proves nothing: :meth:`single_preimage` then looks further.
        """
        lm = np.asarray(targets, np.float64).reshape(-1, 2)
        if len(self.centres) == 0:
            return np.ones(len(lm), bool)
        sigma = self.sigma
        peak = np.hypot(self.amplitudes[:, 0], self.amplitudes[:, 1])[:, None] * (1.0 / (2.0 * math.pi * sigma**2))
        u = lm[:, :, None] - self.centres.T  # (K, 2, N)
        u *= u
        dist = np.sqrt(u[:, 0] + u[:, 1])  # (K, N) |L - c_i|
        scale = -0.5 / sigma**2
        reach: float | np.ndarray = float(peak.sum())  # R_0; then (K, 1)
        for _ in range(3):
            near = np.maximum(dist - reach, 0.0)
            near *= near
            near *= scale
            reach = np.exp(near, out=near) @ peak  # peak (N, 1): |a_i| G(0)
        reach += 0.01  # holds the solver's estimate, within SOLVE_TOLERANCE_PX of the solution, too
        r = np.minimum(np.maximum(dist - reach, sigma), dist + reach)
        slope = r * np.exp(r * r * scale)
        return (slope @ peak)[:, 0] < sigma**2  # sum_i |a_i| max |grad G| < 1

    def _only_preimage(
        self, lm: np.ndarray, p: np.ndarray, candidates: np.ndarray, proven: np.ndarray | None = None
    ) -> np.ndarray:
        """:meth:`single_preimage` for converged solutions ``p`` (``candidates`` marks those; the rest are False);
        ``proven`` is :meth:`one_to_one_near` of ``lm`` where already known."""
        single = candidates & (self.one_to_one_near(lm) if proven is None else proven)
        todo = np.flatnonzero(candidates & ~single)
        if len(todo) == 0:
            return single
        d, jac = self.evaluate(p[todo])
        det = (1.0 + jac[:, 0, 0]) * (1.0 + jac[:, 1, 1]) - jac[:, 0, 1] * jac[:, 1, 0]
        single[todo] = det > 0
        nodes, d_max = self.fold_nodes()
        if len(nodes) == 0:
            return single
        h, w = self.shape
        radius = np.hypot(d[:, 0], d[:, 1]) + d_max + self.sigma
        for k, rad in zip(todo[det > 0].tolist(), radius[det > 0].tolist(), strict=True):
            if np.min(np.hypot(*(nodes - p[k]).T)) > rad:
                continue
            others = self._all_solutions(lm[k])
            inside = (others >= 0).all(axis=1) & (others[:, 0] <= w - 1) & (others[:, 1] <= h - 1)
            far = np.linalg.norm(others - p[k], axis=1) > 0.5
            single[k] = not np.any(inside & far)
        return single

    def _all_solutions(self, target: np.ndarray) -> np.ndarray:
        """(M, 2) distinct converged solutions of ``p + d(p) = target`` (Newton from a grid's low-misfit points)."""
        reach = min(float(np.abs(self.amplitudes).sum(axis=0).max()) / (2 * math.pi * self.sigma**2), 12 * self.sigma)
        spacing = self.sigma / 4
        ticks = np.arange(-reach - spacing, reach + 2 * spacing, spacing)
        grid = np.stack(np.meshgrid(ticks, ticks), -1).reshape(-1, 2) + target
        d, _ = self.evaluate(grid)
        misfit = np.hypot(*(grid + d - target).T)
        starts = grid[misfit < 2.0 * spacing]
        if len(starts) == 0:
            return np.zeros((0, 2))
        cand, res, _ = self._newton(np.repeat(target[None], len(starts), 0), starts, self._all_impulses())
        found: list[np.ndarray] = []
        for q in cand[res < 10 * SOLVE_TOLERANCE_PX]:
            if all(np.linalg.norm(q - f) > 0.5 for f in found):
                found.append(q)
        return np.array(found).reshape(-1, 2)

    def _search(self, target: np.ndarray, p: np.ndarray, res: float) -> tuple[np.ndarray, float]:
        """Last resort for one target (folded, non-invertible field): Newton from the 16 best-separated low-residual
        points of a ``sigma / 4`` grid covering every possible solution; keep the converged one nearest the target.

        Any solution lies within ``max |d| <= sum_i |a_i| / (2 pi sigma^2)`` of the target (capped at 12 sigma).
        """
        reach = min(float(np.abs(self.amplitudes).sum(axis=0).max()) / (2 * math.pi * self.sigma**2), 12 * self.sigma)
        spacing = self.sigma / 4
        ticks = np.arange(-reach, reach + spacing, spacing)
        grid = np.stack(np.meshgrid(ticks, ticks), -1).reshape(-1, 2) + target
        d = np.concatenate([self.evaluate(chunk)[0] for chunk in np.array_split(grid, max(1, len(grid) // 2000))])
        misfit = np.hypot(*(grid + d - target).T)
        starts: list[np.ndarray] = []
        for j in np.argsort(misfit):
            if len(starts) == 16:
                break
            if all(np.abs(grid[j] - q).max() > 2 * spacing for q in starts):
                starts.append(grid[j])
        cand, cand_res, _ = self._newton(
            np.repeat(target[None], len(starts), 0), np.array(starts), self._all_impulses()
        )
        ok = cand_res < SOLVE_TOLERANCE_PX
        if np.any(ok):
            best = np.flatnonzero(ok)[np.argmin(np.linalg.norm(cand[ok] - target, axis=1))]
            return cand[best], float(cand_res[best])
        best = int(np.argmin(cand_res))
        return (cand[best], float(cand_res[best])) if cand_res[best] < res else (p, res)

    def _newton_few(
        self, lm: np.ndarray, evaluations: int = 6
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The common case for few impulses (at most :data:`FEW_IMPULSES`): plain Newton from ``p = L`` for all
        targets at once, in float64, with the closed-form Jacobian and the 2 x 2 systems solved in closed form.

        Positions are scaled by ``k = 1 / (sqrt(2) sigma)``, so each impulse weighs ``G = exp(-|v|^2)`` with ``v``
        the scaled offset. A step ``delta`` certifies its result: the residual after it is at most ``B |delta|^2``
        (:meth:`_hessian_bound`), so the loop ends, without evaluating the field again, once that bound is below
        :data:`SOLVE_TOLERANCE_PX` for every target. A target counts as solved when its bound is below the
        tolerance, ``det(I + J) > 1e-3`` at every evaluation and it moved at most ``2 sigma`` (as in
        :meth:`_quick_newton`); the rest go to the careful path of :meth:`invert`. Nothing can overflow while
        ``det > 1e-3`` (checked before each step), so no ``np.errstate`` is needed. The loop is written for few numpy
        calls: on a machine shared with other work, caches are cold and each call costs microseconds.

        Returns ``(p, residual bound (K,) px, det(I + J), solved (K,) bool)``.
        """
        k = 1.0 / (math.sqrt(2.0) * self.sigma)
        n_pts, n_imp = len(lm), len(self.centres)
        centres = self.centres.T * k  # (2, N)
        amp = self.amplitudes * (k / (2.0 * math.pi * self.sigma**2))  # (N, 2): G @ amp is d, scaled
        tol = SOLVE_TOLERANCE_PX * k * k / self._hessian_bound()  # on |scaled step|^2
        target = lm * k
        s = target.copy()
        res = np.full(n_pts, np.inf)
        weights = np.empty((n_pts, 3, n_imp))  # [G; G v_x; G v_y] per target and impulse
        g, gv, flat = weights[:, 0], weights[:, 1:], weights.reshape(-1, n_imp)
        converged = False
        for _ in range(evaluations):
            v = s[:, :, None] - centres  # (K, 2, N)
            np.multiply(v, v, out=gv)
            np.add(gv[:, 0], gv[:, 1], out=g)
            np.negative(g, out=g)
            np.exp(g, out=g)
            np.multiply(g[:, None], v, out=gv)
            # f: d_x, d_y, then sum G v_j a_i for (j, i) = (x, x), (x, y), (y, x), (y, y); J_ij = -2 sum G v_j a_i
            f = (flat @ amp).reshape(n_pts, 6)
            r = s - target
            r += f[:, :2]
            # adj(I + J) row by row: [1 - 2 f_yy, 2 f_yx; 2 f_xy, 1 - 2 f_xx] (f_ji = sum G v_j a_i)
            adj = f[:, 5:1:-1] * _ADJ_SIGN
            adj += _ADJ_ONE
            det = adj[:, 0] * adj[:, 3] - adj[:, 1] * adj[:, 2]
            if det.min() <= 1e-3:
                break
            prod = adj.reshape(n_pts, 2, 2) * r[:, None, :]
            step = prod[:, :, 0] + prod[:, :, 1]
            step /= det[:, None]
            s -= step
            step *= step
            res = step[:, 0] + step[:, 1]
            if res.max() < tol:
                converged = True
                break
        p = s / k
        near = np.abs(p - lm) <= 2.0 * self.sigma
        ok = near.all(axis=1)
        if not converged:
            ok &= (res < tol) & (det > 1e-3)
        return p, res * (SOLVE_TOLERANCE_PX / tol), det, ok

    def _quick_newton(
        self, lm: np.ndarray, impulses: tuple[np.ndarray, np.ndarray, np.ndarray], evaluations: int = 5
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The common case: plain Newton from ``p = L`` for a few field evaluations, each residual evaluated.

        A point counts as solved when its evaluated residual is below :data:`SOLVE_TOLERANCE_PX`, ``det(I + J) >
        1e-3`` there and it moved at most ``2 sigma``; the rest go to the careful path of :meth:`invert`.

        Returns ``(p, residual (K,), det(I + J) at p, solved (K,) bool)``.
        """
        p = lm.copy()
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for i in range(evaluations):
                d, jac = _field_at(p, *impulses, self.sigma)
                r = p + d - lm
                res = np.hypot(r[:, 0], r[:, 1])
                a11, a12, a21, a22 = 1.0 + jac[:, 0, 0], jac[:, 0, 1], jac[:, 1, 0], 1.0 + jac[:, 1, 1]
                det = a11 * a22 - a12 * a21
                ok = (res < SOLVE_TOLERANCE_PX) & (det > 1e-3)
                if ok.all() or i == evaluations - 1:
                    break
                step = np.stack([a22 * r[:, 0] - a12 * r[:, 1], a11 * r[:, 1] - a21 * r[:, 0]], axis=1) / det[:, None]
                p = np.where(ok[:, None], p, p - step)
            ok &= np.abs(p - lm).max(axis=1) <= 2.0 * self.sigma
        return p, res, det, ok

    def _newton(
        self, lm: np.ndarray, p: np.ndarray, impulses: tuple[np.ndarray, np.ndarray, np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Newton iterations for ``p + d(p) = lm``.

        Returns ``(best p, its residual bound (K,), det(I + J) there)``. The residual is the evaluated one, or,
        after a final pure Newton step ``delta``, the Taylor bound ``B |delta|^2`` with ``B`` from
        :meth:`_hessian_bound` (the remainder of the linearisation that Newton zeroes), which saves re-evaluating
        the field just to confirm convergence.
        """
        best = p.copy()
        best_res = np.full(len(lm), np.inf)
        det = np.ones(len(lm))
        limit = 2.0 * self.sigma  # the field changes on the scale sigma: never jump further per iteration
        bound = self._hessian_bound()
        for _ in range(_MAX_NEWTON_ITERATIONS):
            d, jac = _field_at(p, *impulses, self.sigma)
            r = p + d - lm
            res = np.hypot(r[:, 0], r[:, 1])
            a11, a12 = 1.0 + jac[:, 0, 0], jac[:, 0, 1]
            a21, a22 = jac[:, 1, 0], 1.0 + jac[:, 1, 1]
            det_p = a11 * a22 - a12 * a21
            better = res < best_res
            best[better], best_res[better], det[better] = p[better], res[better], det_p[better]
            todo = best_res >= SOLVE_TOLERANCE_PX
            if not np.any(todo):
                break
            safe = np.abs(det_p) > 1e-3
            inv = 1.0 / np.where(safe, det_p, 1.0)
            step = np.stack([(a22 * r[:, 0] - a12 * r[:, 1]) * inv, (a11 * r[:, 1] - a21 * r[:, 0]) * inv], axis=1)
            step[~safe] = 0.5 * r[~safe]
            norm = np.hypot(step[:, 0], step[:, 1])
            step *= np.minimum(1.0, limit / np.maximum(norm, 1e-300))[:, None]
            p = p - step
            certified = safe & (norm <= limit) & (bound * norm * norm < 0.1 * SOLVE_TOLERANCE_PX)
            if np.all(certified | ~todo):
                take = todo & (bound * norm * norm < best_res)
                best[take], best_res[take] = p[take], bound * norm[take] ** 2
                break
        return best, best_res, det

    def _hessian_bound(self) -> float:
        """``B`` with ``|r(p + delta) - r(p) - (I + J) delta| <= B |delta|^2`` everywhere.

        Along any unit direction the second derivative of the unit-integral Gaussian is at most ``1 / (2 pi
        sigma^4)`` in magnitude (at its centre), so ``B = sqrt(S_x^2 + S_y^2) / (4 pi sigma^4)`` with
        ``S_c = sum_i |a_ic|``.
        """
        sx, sy = np.abs(self.amplitudes).sum(axis=0).tolist()
        return math.hypot(sx, sy) / (4.0 * math.pi * self.sigma**4)


def _field_at(
    p: np.ndarray, cx: np.ndarray, cy: np.ndarray, amp: np.ndarray, sigma: float
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form field and Jacobian at ``p (K, 2)``.

    Impulses come as float32 positions scaled by ``1 / (sqrt(2) sigma)``, ``cx, cy`` (K or 1, M), and float32
    amplitudes times ``1 / (2 pi sigma^2)``, ``amp`` (K or 1, M, 2), zero amplitudes padding ragged neighbour
    lists (see :meth:`GaussianImpulseField._all_impulses`). So ``G = exp(-(vx^2 + vy^2))`` with ``v`` the scaled
    offsets. float32 moves each offset by at most ~5e-5 px, which changes the field by ``|J|`` times that.

    Returns:
        ``(d (K, 2) float64, jac (K, 2, 2) float64)``.
    """
    scale = np.float32(1.0 / (math.sqrt(2.0) * sigma))
    ps = p.astype(np.float32) * scale
    vx = ps[:, 0:1] - cx
    vy = ps[:, 1:2] - cy
    weights = np.empty((len(p), 3, vx.shape[1]), np.float32)
    g = weights[:, 0]
    np.multiply(vx, vx, out=g)
    g += vy * vy
    # Clamp at exp(-60) ~ 1e-26 of the peak: smaller float32 values become denormals, 100x slower in every product.
    np.minimum(g, np.float32(60.0), out=g)
    np.negative(g, out=g)
    np.exp(g, out=g)
    np.multiply(g, vx, out=weights[:, 1])
    np.multiply(g, vy, out=weights[:, 2])
    if amp.shape[0] == 1:  # shared impulses: one (3 K, M) @ (M, 2) product
        sums = (weights.reshape(-1, weights.shape[2]) @ amp[0]).reshape(len(p), 3, 2)
    else:
        sums = np.matmul(weights, amp)
    sums = sums.astype(np.float64)  # (K, 3, 2): [d; sum G v_x a; sum G v_y a]
    # dG/dx = -2 v_x G d(v_x)/dx = -(sqrt(2) / sigma) v_x G
    jac = sums[:, 1:, :].transpose(0, 2, 1) * (-math.sqrt(2.0) / sigma)
    return sums[:, 0, :], jac


def sample_elastic_field(
    shape: tuple[int, int], n_samples: int, amplitude_px: float, sigma: float, rng: np.random.Generator
) -> GaussianImpulseField:
    """Draw an impulse field: ``n_samples`` pixel positions uniform over the image (with replacement), each with an
    impulse amplitude uniform in ``[-amplitude_px, amplitude_px]`` in x and in y, smoothed by the unit-integral
    Gaussian of width ``sigma``. A lone impulse of amplitude ``a`` moves its centre by ``a / (2 pi sigma^2)``.

    :class:`ElasticWarp` derives ``amplitude_px`` from the paper's ``alpha`` (``alpha**2`` as published).

    Args:
        shape: image ``(h, w)``.
        n_samples: number of impulses nS.
        amplitude_px: impulse amplitude bound before smoothing.
        sigma: Gaussian width in pixels.
        rng: the numpy generator to draw from.

    All four numbers of an impulse come from one ``rng.random`` call: the column is ``floor(u * w)`` for ``u``
    uniform in ``[0, 1)`` (each of the ``w`` columns has probability ``1 / w`` to within ``2^-53``; ``u * w`` rounds
    below ``w``), the row likewise, and the amplitude ``-A + 2 A u``, the formula of ``rng.uniform(-A, A)``. One call
    instead of three: each costs tens of microseconds when the generator's code is not in the CPU caches.
    """
    h, w = int(shape[0]), int(shape[1])
    u = rng.random((n_samples, 4))
    centres = (u[:, :2] * (w, h)).astype(np.int64)
    amplitudes = u[:, 2:] * (2.0 * amplitude_px) - amplitude_px
    return GaussianImpulseField(centres, amplitudes, sigma, (h, w))


def perimeter_points(box: np.ndarray, per_edge: int = 4) -> np.ndarray:
    """(4 per_edge, 2) points along the outline of the pixel box ``(x1, y1, x2, y2)``, corners included."""
    x1, y1, x2, y2 = (float(v) for v in box[:4])
    t = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    top = np.stack([x1 + t * (x2 - x1), np.full_like(t, y1)], 1)
    right = np.stack([np.full_like(t, x2), y1 + t * (y2 - y1)], 1)
    bottom = np.stack([x2 - t * (x2 - x1), np.full_like(t, y2)], 1)
    left = np.stack([np.full_like(t, x1), y2 - t * (y2 - y1)], 1)
    return np.concatenate([top, right, bottom, left])


#: How ``alpha`` enters the displacement: ``"published"`` as the paper's code does it (impulses of amplitude
#: ``alpha * U(-1, 1)`` are blurred and the blurred field is multiplied by ``alpha`` again), ``"once"`` with
#: ``alpha`` as the impulse amplitude bound only.
ALPHA_SCALINGS: tuple[str, ...] = ("published", "once")


class ElasticWarp(DualTransform):
    """The paper's elastic warp, with landmarks moved exactly to where their pixel went.

    Sample ``n_samples`` pixel positions uniformly; give each an impulse uniform in ``[-alpha, alpha]`` in x and y
    (every other entry of the two impulse images is 0); convolve both with a unit-integral Gaussian of width
    ``sigma``; with ``alpha_scaling="published"`` multiply the result by ``alpha`` again, as the original
    implementation does; output pixel ``p`` takes input pixel ``p + d(p)`` (``cv2.remap``). The smoothed field is
    computed in closed form (:class:`GaussianImpulseField`), never by a full-image blur; each landmark ``L`` goes
    to the solution ``p`` of ``p + d(p) = L`` (Newton, sub-pixel), and the bbox to the enclosing box of its outline
    taken through the same inverse.

    **What alpha means.** A lone impulse moves its neighbourhood by at most :meth:`peak_shift_px`:
    ``alpha**2 / (2 pi sigma**2)`` as published (15.9 px for the paper's best ``alpha = 100, sigma = 10`` at
    224 x 224; 24.9 px for the code's defaults ``alpha = 500, sigma = 40``), ``alpha / (2 pi sigma**2)`` with
    ``"once"`` (0.16 px: what this project did before, a no-op). ``reference_size_px`` makes the parameters
    resolution-independent: on an image whose shorter side is ``S``, sigma becomes ``sigma * S / reference`` and
    the shift scales by ``S / reference`` too, so the warp looks the same at the 128 px CPU input as at the paper's
    224 px. The generalised form (many impulses, ``n_samples`` in the thousands) stays available: the shift of
    overlapping impulses grows as the square root of their number.

    **Folds.** Impulses of ~16 px on sigma = 10 can fold the image (``det(I + J) <= 0`` somewhere): the warped
    image then shows some input pixels twice, or mirrored. A landmark whose pixel appears more than once in the
    output image, or lands on a mirrored patch, has no single true position: its coordinates become NaN, so the
    dataset marks it invisible (never misplaced). Most landmarks are settled by a short proof that the map is
    one-to-one around them (:meth:`GaussianImpulseField.one_to_one_near`); near a possible fold the Jacobian is
    checked on a grid and, where needed, every solution is searched for.

    Args:
        n_samples: nS, the number of impulses (paper code default: 3).
        alpha: impulse amplitude parameter (paper, best on CTU: 100); see ``alpha_scaling``.
        sigma: Gaussian width in pixels at the reference size (paper: 10).
        p: probability of applying (paper code: 0.6).
        alpha_scaling: ``"published"`` (alpha applied twice) or ``"once"``; see :data:`ALPHA_SCALINGS`.
        reference_size_px: image side the parameters are given for (e.g. 224), or None to use them as they are.
        border_mode: OpenCV border mode for pixels whose source lies outside the image.
        border_value: fill value when ``border_mode`` is ``cv2.BORDER_CONSTANT``.
        interpolation: OpenCV interpolation flag for the image.
    """

    def __init__(
        self,
        n_samples: int = 3,
        alpha: float = 100.0,
        sigma: float = 10.0,
        p: float = 0.6,
        alpha_scaling: str = "published",
        reference_size_px: float | None = None,
        border_mode: int = cv2.BORDER_REFLECT_101,
        border_value: float | tuple[float, ...] = 0.0,
        interpolation: int = cv2.INTER_LINEAR,
    ) -> None:
        super().__init__(p=_probability(p))
        if int(n_samples) != n_samples or n_samples < 0:
            raise ValueError(f"ElasticWarp: n_samples must be an integer >= 0, got {n_samples!r}")
        if alpha_scaling not in ALPHA_SCALINGS:
            raise ValueError(f"ElasticWarp: alpha_scaling must be one of {ALPHA_SCALINGS}, got {alpha_scaling!r}")
        self.n_samples = int(n_samples)
        self.alpha = _positive("alpha", alpha, allow_zero=True)
        self.sigma = _positive("sigma", sigma)
        self.alpha_scaling = alpha_scaling
        self.reference_size_px = (
            None if reference_size_px is None else _positive("reference_size_px", reference_size_px)
        )
        self.border_mode = int(border_mode)
        self.border_value = _border_value("border_value", border_value)
        self.interpolation = int(interpolation)

    def field_parameters(self, shape: tuple[int, ...]) -> tuple[float, float]:
        """``(impulse amplitude bound px, sigma px)`` on an image of ``shape`` (h, w, ...)."""
        scale = 1.0 if self.reference_size_px is None else min(shape[0], shape[1]) / self.reference_size_px
        amplitude = self.alpha**2 if self.alpha_scaling == "published" else self.alpha
        # sigma scales with the image and the shift a / (2 pi sigma^2) with it too: a scales with its cube.
        return amplitude * scale**3, self.sigma * scale

    def peak_shift_px(self, shape: tuple[int, ...]) -> float:
        """Largest displacement one impulse causes on an image of ``shape``: ``amplitude / (2 pi sigma^2)``."""
        amplitude, sigma = self.field_parameters(shape)
        return amplitude / (2.0 * math.pi * sigma**2)

    @property
    def targets_as_params(self) -> list[str]:
        return ["image"]

    def get_params_dependent_on_data(self, params: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
        shape = params["shape"]
        h, w = int(shape[0]), int(shape[1])
        amplitude, sigma = self.field_parameters((h, w))
        field = sample_elastic_field((h, w), self.n_samples, amplitude, sigma, self.random_generator)
        # Keypoints and bbox outlines are inverted together in one Newton solve; apply_to_* pick their rows.
        keypoints = data.get("keypoints")
        kp_xy = np.zeros((0, 2)) if keypoints is None or len(keypoints) == 0 else np.asarray(keypoints)[:, :2]
        bboxes = data.get("bboxes")
        scale = np.array([w, h, w, h], np.float64)
        boxes: Any = [] if bboxes is None else np.asarray(bboxes, np.float64)
        outlines = [self._outline(b[:4] * scale, sigma) for b in boxes]
        moved, single = field.invert_and_check(np.concatenate([kp_xy, *outlines]), len(kp_xy))
        # A landmark shown twice or mirrored by a fold has no one position: NaN, which the caller makes invisible.
        moved[: len(kp_xy)][~single] = np.nan
        splits = np.cumsum([len(kp_xy)] + [len(o) for o in outlines])
        return {
            "field": field,
            "maps": field.remap_maps(),
            "solved": (np.array(kp_xy, np.float64), np.split(moved, splits)),
        }

    def _outline(self, box_px: np.ndarray, sigma: float) -> np.ndarray:
        """Outline points of a pixel box, at most ``sigma`` apart (at least 4 per edge)."""
        longest = float(max(box_px[2] - box_px[0], box_px[3] - box_px[1], 0.0))
        return perimeter_points(box_px, max(4, int(math.ceil(longest / sigma))))

    def _remap(self, img: np.ndarray, maps: np.ndarray, interpolation: int) -> np.ndarray:
        return apply_maps(img, maps, interpolation, self.border_mode, self.border_value)

    def apply(self, img: np.ndarray, maps: np.ndarray, **params: Any) -> np.ndarray:
        return self._remap(img, maps, self.interpolation)

    def apply_to_mask(self, mask: np.ndarray, maps: np.ndarray, **params: Any) -> np.ndarray:
        return self._remap(mask, maps, cv2.INTER_NEAREST)

    def apply_to_keypoints(
        self,
        keypoints: np.ndarray,
        field: GaussianImpulseField,
        solved: tuple[np.ndarray, list[np.ndarray]] | None = None,
        **params: Any,
    ) -> np.ndarray:
        out = np.array(keypoints, copy=True)
        if out.size == 0:
            return out
        xy = np.asarray(keypoints[:, :2], np.float64)
        if solved is not None and solved[0].shape == xy.shape and np.array_equal(solved[0], xy):
            out[:, :2] = solved[1][0]
        else:  # keypoints other than those seen when the parameters were drawn (e.g. a replay)
            moved, single = field.invert_and_check(xy)
            moved[~single] = np.nan
            out[:, :2] = moved
        return out

    def apply_to_bboxes(
        self,
        bboxes: np.ndarray,
        field: GaussianImpulseField,
        shape: tuple[int, ...],
        solved: tuple[np.ndarray, list[np.ndarray]] | None = None,
        **params: Any,
    ) -> np.ndarray:
        out = np.array(bboxes, copy=True)
        if out.size == 0:
            return out
        h, w = shape[:2]
        scale = np.array([w, h, w, h], np.float64)
        if solved is not None and len(solved[1]) == len(bboxes) + 2:
            moved = solved[1][1:-1]
        else:
            moved = [field.invert(self._outline(b * scale, field.sigma))[0] for b in bboxes[:, :4].astype(np.float64)]
        out[:, :4] = np.stack([np.concatenate([m.min(axis=0), m.max(axis=0)]) for m in moved]) / scale
        return out

    def get_transform_init_args_names(self) -> tuple[str, ...]:
        return (
            "n_samples", "alpha", "sigma", "alpha_scaling", "reference_size_px", "border_mode", "border_value",
            "interpolation",
        )  # fmt: skip


def warp_with_landmarks(
    image: np.ndarray, landmarks: np.ndarray, field: GaussianImpulseField, border_mode: int = cv2.BORDER_REFLECT_101
) -> tuple[np.ndarray, np.ndarray]:
    """Warp ``image (H, W, C)`` by ``field`` and move ``landmarks (K, 2)`` with it, outside :class:`A.Compose`.

    Returns:
        ``(warped (H, W, C) same dtype, landmarks (K, 2) float64)``; rows are never dropped.
    """
    warped = apply_maps(image, field.remap_maps(), cv2.INTER_LINEAR, border_mode)
    return warped, field.invert(landmarks)[0]


def apply_maps(
    image: np.ndarray,
    maps: np.ndarray,
    interpolation: int = cv2.INTER_LINEAR,
    border_mode: int = cv2.BORDER_REFLECT_101,
    border_value: float | tuple[float, ...] = 0.0,
) -> np.ndarray:
    """``cv2.remap`` of ``image`` by absolute ``maps (H, W, 2)`` float32, whichever way the two channels are stored.

    Interleaved maps go in as one two-channel map; maps stored as two planes (what
    :meth:`GaussianImpulseField.remap_maps` returns for few impulses) go in as two one-channel maps, without a copy.
    OpenCV gives the same pixels either way.
    """
    if maps.strides[2] == maps.itemsize:
        return cv2.remap(image, maps, None, interpolation, borderMode=border_mode, borderValue=border_value)
    return cv2.remap(image, maps[..., 0], maps[..., 1], interpolation, borderMode=border_mode, borderValue=border_value)


def sample_bilinear(maps: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Sample an (H, W, C) map at (K, 2) float ``(x, y)`` points (clamped to the map), as ``cv2.remap`` does between
    pixels; float64 (K, C). Used to check landmarks against the actual remap maps."""
    h, w = maps.shape[:2]
    x = np.clip(pts[:, 0], 0, w - 1.000001)
    y = np.clip(pts[:, 1], 0, h - 1.000001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    m = maps.astype(np.float64)
    top = m[y0, x0] * (1 - fx) + m[y0, x0 + 1] * fx
    bottom = m[y0 + 1, x0] * (1 - fx) + m[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy
