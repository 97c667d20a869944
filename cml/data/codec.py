"""Gaussian heatmap codec: one object encodes training targets and decodes predictions.

Pure numpy (no torch) so the robot-side runner can decode onnxruntime outputs with it.

Coordinate convention: pixel centres. A point at input pixel ``x_in`` sits at heatmap coordinate
``x_hm = (x_in + 0.5) * W_hm / W_in - 0.5`` (and the same for y); decoding applies the inverse, so encode/decode
round trips in input pixels for any ratio of input to heatmap size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_EPS = 1e-10


@dataclass(frozen=True)
class Decoded:
    """Decoded landmarks.

    Attributes:
        positions: (..., K, 2) float32 sub-pixel ``(x, y)`` in input pixels.
        confidence: (..., K) float32: for Gaussian maps the value at the peak (1.0 for a perfect target); for
            spatial-softmax logits the share of the distribution's mass inside the covariance window.
        covariance: (..., K, 2, 2) float32 covariance of the heatmap mass around its peak, input pixels squared.
    """

    positions: np.ndarray
    confidence: np.ndarray
    covariance: np.ndarray

    @property
    def uncertainty(self) -> np.ndarray:
        """(..., K) largest eigenvalue of :attr:`covariance` (px²): the stretching policy's landmark uncertainty."""
        return np.linalg.eigvalsh(self.covariance.astype(np.float64))[..., -1].astype(np.float32)


class HeatmapCodec:
    """Encode landmarks into Gaussian heatmaps and decode heatmaps back to sub-pixel landmarks.

    Args:
        input_size: ``(w, h)`` of the network input image in pixels.
        heatmap_size: ``(w, h)`` of the heatmaps.
        sigma: Gaussian standard deviation in heatmap pixels.
        cov_radius: half-width (heatmap pixels) of the window around the peak used for the covariance;
            default ``3 * sigma``.
        heatmap_output: what the maps to decode are: ``"gaussian"`` (peak-1 Gaussians, as the targets) or
            ``"spatial_softmax"`` (per-map logits of a distribution over the pixels, see
            :class:`cml.models.network.LandmarkCategoryNet`). Logits are turned into peak-1 maps ``exp(l - max l)``
            before decoding, so the Newton step on their log is exact for quadratic logits, the covariance is that
            of the predicted distribution near its mode, and the confidence is the share of the distribution's mass
            inside the covariance window (1 for a single sharp peak, low for a spread or multi-modal map).
    """

    def __init__(
        self,
        input_size: tuple[int, int],
        heatmap_size: tuple[int, int],
        sigma: float = 2.0,
        cov_radius: int | None = None,
        heatmap_output: str = "gaussian",
    ) -> None:
        if heatmap_output not in ("gaussian", "spatial_softmax"):
            raise ValueError(f"heatmap_output must be 'gaussian' or 'spatial_softmax', got {heatmap_output!r}")
        self.heatmap_output = heatmap_output
        if sigma <= 0:
            raise ValueError(f"sigma must be > 0, got {sigma}")
        if min(*input_size, *heatmap_size) <= 0:
            raise ValueError(f"sizes must be positive, got input {input_size}, heatmap {heatmap_size}")
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.heatmap_size = (int(heatmap_size[0]), int(heatmap_size[1]))
        self.sigma = float(sigma)
        self.cov_radius = int(cov_radius) if cov_radius is not None else max(1, int(np.ceil(3 * sigma)))
        self._scale = np.array(
            [self.heatmap_size[0] / self.input_size[0], self.heatmap_size[1] / self.input_size[1]], np.float64
        )

    # -- coordinate maps -------------------------------------------------------------------------------------------
    def to_heatmap(self, points_px: np.ndarray) -> np.ndarray:
        """(..., 2) input pixels -> heatmap pixels."""
        return ((np.asarray(points_px, np.float64) + 0.5) * self._scale - 0.5).astype(np.float64)

    def to_input(self, points_hm: np.ndarray) -> np.ndarray:
        """(..., 2) heatmap pixels -> input pixels."""
        return (np.asarray(points_hm, np.float64) + 0.5) / self._scale - 0.5

    # -- encode ----------------------------------------------------------------------------------------------------
    def encode(self, landmarks: np.ndarray, visible: np.ndarray) -> np.ndarray:
        """Gaussian targets.

        Args:
            landmarks: (K, 2) float input pixels.
            visible: (K,) flags; a map is all zeros where the flag is 0 or the point is non-finite.

        Returns:
            heatmaps (K, H_hm, W_hm) float32 with peak value 1 at the landmark.
        """
        landmarks = np.asarray(landmarks)
        k = landmarks.shape[0]
        w, h = self.heatmap_size
        out = np.zeros((k, h, w), np.float32)
        centres = self.to_heatmap(landmarks)
        xs = np.arange(w, dtype=np.float64)
        ys = np.arange(h, dtype=np.float64)
        inv = 1.0 / (2.0 * self.sigma**2)
        for i in range(k):
            cx, cy = centres[i]
            if not visible[i] or not (np.isfinite(cx) and np.isfinite(cy)):
                continue
            gx = np.exp(-((xs - cx) ** 2) * inv)
            gy = np.exp(-((ys - cy) ** 2) * inv)
            out[i] = np.outer(gy, gx)
        return out

    # -- decode ----------------------------------------------------------------------------------------------------
    def decode(self, heatmaps: np.ndarray) -> Decoded:
        """Sub-pixel decoding with a confidence and a covariance per map.

        The integer peak is refined by one Newton step on the log-heatmap over its 3×3 neighbourhood (exact for a
        Gaussian, also at the border); where the log surface is not concave there (flat or noisy maps) the raw values
        are used, and a refinement is kept only if it stays within one pixel of the integer peak. The covariance
        is the second moment of the non-negative heatmap mass in a ``(2r+1)²`` window around the peak, taken about
        the refined position.

        Args:
            heatmaps: (..., K, H, W) float array.

        Returns:
            :class:`Decoded` with leading shape ``(..., K)``.
        """
        hm = np.asarray(heatmaps, dtype=np.float32)
        if hm.ndim < 3:
            raise ValueError(f"heatmaps must be (..., K, H, W), got shape {hm.shape}")
        lead = hm.shape[:-2]
        h, w = hm.shape[-2:]
        flat = hm.reshape(-1, h, w)
        m = flat.shape[0]
        if self.heatmap_output == "spatial_softmax":  # logits -> peak-1 maps exp(l - max l)
            flat = np.exp(flat - flat.reshape(m, -1).max(axis=1)[:, None, None])
        idx = flat.reshape(m, -1).argmax(axis=1)
        py, px = np.divmod(idx, w)
        conf = flat[np.arange(m), py, px]

        # Newton step over a 3x3 neighbourhood kept inside the map: at a border peak the neighbourhood's centre moves
        # one pixel inward (the quadratic model of a log-Gaussian is exact anywhere, so the step still lands on it).
        cx = np.clip(px, 1, max(w - 2, 1)) if w >= 3 else px
        cy = np.clip(py, 1, max(h - 2, 1)) if h >= 3 else py
        base = np.stack([cx, cy], axis=1).astype(np.float64)
        pos_hm = np.stack([px, py], axis=1).astype(np.float64)
        if w >= 3 and h >= 3:
            ar = np.arange(m)[:, None, None]
            oy = np.arange(-1, 2)[None, :, None]
            ox = np.arange(-1, 2)[None, None, :]
            nb = flat[ar, cy[:, None, None] + oy, cx[:, None, None] + ox].astype(np.float64)
            done = np.zeros(m, bool)
            for use_log in (True, False):
                vals = np.log(np.maximum(nb, _EPS)) if use_log else nb
                dx = 0.5 * (vals[:, 1, 2] - vals[:, 1, 0])
                dy = 0.5 * (vals[:, 2, 1] - vals[:, 0, 1])
                dxx = vals[:, 1, 2] - 2 * vals[:, 1, 1] + vals[:, 1, 0]
                dyy = vals[:, 2, 1] - 2 * vals[:, 1, 1] + vals[:, 0, 1]
                dxy = 0.25 * (vals[:, 2, 2] - vals[:, 2, 0] - vals[:, 0, 2] + vals[:, 0, 0])
                det = dxx * dyy - dxy**2
                todo = ~done & (dxx < 0) & (det > 1e-12)
                if use_log:
                    todo &= (nb > _EPS).all(axis=(1, 2))
                safe_det = np.where(todo, det, 1.0)
                step = np.stack([-(dyy * dx - dxy * dy) / safe_det, -(dxx * dy - dxy * dx) / safe_det], axis=1)
                cand = base + step
                # Accept only a refinement that stays within one pixel of the integer peak.
                ok = todo & (np.abs(cand - pos_hm) <= 1.0).all(axis=1)
                pos_hm[ok] = cand[ok]
                done |= ok

        cov_hm, window_mass = self._window_covariance(flat, px, py, pos_hm)
        if self.heatmap_output == "spatial_softmax":
            conf = window_mass / np.maximum(flat.reshape(m, -1).sum(axis=1, dtype=np.float64), _EPS)
        s = 1.0 / self._scale  # heatmap px -> input px
        cov_in = cov_hm * np.outer(s, s)[None]
        positions = self.to_input(pos_hm)
        return Decoded(
            positions=positions.reshape(*lead, 2).astype(np.float32),
            confidence=conf.reshape(lead).astype(np.float32),
            covariance=cov_in.reshape(*lead, 2, 2).astype(np.float32),
        )

    def _window_covariance(
        self, flat: np.ndarray, px: np.ndarray, py: np.ndarray, centre: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(covariance (m, 2, 2) heatmap px², non-negative mass inside the window (m,))``."""
        m, h, w = flat.shape
        r = self.cov_radius
        offs = np.arange(-r, r + 1)
        ys = np.clip(py[:, None] + offs[None], 0, h - 1)  # (m, 2r+1)
        xs = np.clip(px[:, None] + offs[None], 0, w - 1)
        valid_y = (py[:, None] + offs[None] >= 0) & (py[:, None] + offs[None] < h)
        valid_x = (px[:, None] + offs[None] >= 0) & (px[:, None] + offs[None] < w)
        win = flat[np.arange(m)[:, None, None], ys[:, :, None], xs[:, None, :]].astype(np.float64)
        win = np.maximum(win, 0.0) * (valid_y[:, :, None] & valid_x[:, None, :])
        mass = win.sum(axis=(1, 2))
        gx = xs.astype(np.float64)[:, None, :] - centre[:, 0, None, None]
        gy = ys.astype(np.float64)[:, :, None] - centre[:, 1, None, None]
        safe = np.where(mass > _EPS, mass, 1.0)
        cxx = (win * gx * gx).sum(axis=(1, 2)) / safe
        cyy = (win * gy * gy).sum(axis=(1, 2)) / safe
        cxy = (win * gx * gy).sum(axis=(1, 2)) / safe
        cov = np.stack([np.stack([cxx, cxy], -1), np.stack([cxy, cyy], -1)], -2)
        # An empty map carries no information: report the window's uniform spread.
        uniform = ((2 * r + 1) ** 2 - 1) / 12.0
        cov[mass <= _EPS] = np.eye(2) * uniform
        return cov, mass
