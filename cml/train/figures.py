"""Figures of an evaluation: confusion matrix, NE per landmark, loss curves, and the landmark overlay gallery.

Plots use matplotlib's Agg canvas directly (no pyplot, no global backend switch); overlays are drawn with OpenCV.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cml.data.tables import LANDMARK_SHORT, NUM_LANDMARKS
from cml.train.result_tables import NERow, ne_row_values

__all__ = [
    "GALLERY_TITLE_H",
    "LANDMARK_COLORS_RGB",
    "overlay_gallery",
    "plot_confusion_matrix",
    "plot_loss_curves",
    "plot_ne_per_landmark",
]

#: One RGB colour per landmark slot (LANDMARK_NAMES order), used by every overlay.
LANDMARK_COLORS_RGB: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75),  # L.Col red
    (60, 180, 75),  # R.Col green
    (255, 225, 25),  # L.Slv yellow
    (0, 130, 200),  # R.Slv blue
    (245, 130, 48),  # L.Wst orange
    (145, 30, 180),  # R.Wst purple
    (70, 240, 240),  # L.Hem cyan
    (240, 50, 230),  # R.Hem magenta
)
#: Height in pixels of the title band above every gallery tile.
GALLERY_TITLE_H = 24
_LEGEND_ROW_H = 22
_LEGEND_ENTRY_W = 84
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _save_figure(fig: Figure, path: str | Path, dpi: int) -> None:
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(target, dpi=dpi, format="png")


def plot_confusion_matrix(
    cm: np.ndarray,
    class_names: Sequence[str],
    path: str | Path,
    *,
    figsize: tuple[float, float] | None = None,
    dpi: int = 100,
    title: str | None = None,
) -> list[int]:
    """``cm (C, C)`` counts (rows true, columns predicted) -> PNG of the classes that occur.

    A class is kept when it appears as a true or a predicted class; cells are coloured by the fraction of their
    row (recall per true class) and, up to 30 classes, annotated with their count.

    Args:
        cm: (C, C) non-negative integer counts, e.g. :func:`~cml.metrics.confusion_matrix`.
        class_names: C names.
        path: the PNG to write.
        figsize: inches ``(w, h)``; default grows with the number of kept classes.
        dpi: pixels per inch (the PNG is ``figsize * dpi`` pixels).
        title: optional figure title.

    Returns:
        The indices of the kept classes, in order.

    Raises:
        ValueError: for a non-square matrix, a name count that does not match, or a matrix with no count.
    """
    mat = np.asarray(cm)
    if mat.ndim != 2 or mat.shape[0] != mat.shape[1]:
        raise ValueError(f"plot_confusion_matrix: cm must be square (C, C), got {mat.shape}")
    if len(class_names) != mat.shape[0]:
        raise ValueError(f"plot_confusion_matrix: {len(class_names)} class_names for a {mat.shape[0]}-class matrix")
    if np.any(mat < 0) or mat.sum() == 0:
        raise ValueError("plot_confusion_matrix: cm must hold non-negative counts, at least one non-zero")
    kept = np.flatnonzero((mat.sum(axis=0) > 0) | (mat.sum(axis=1) > 0))
    sub = mat[np.ix_(kept, kept)]
    n = len(kept)
    rows = sub.sum(axis=1, keepdims=True)
    frac = np.divide(sub, rows, out=np.zeros(sub.shape, np.float64), where=rows > 0)
    if figsize is None:
        side = max(4.0, 0.45 * n + 2.5)
        figsize = (side, side - 0.5)
    fig = Figure(figsize=figsize)
    ax = fig.add_subplot()
    im = ax.imshow(frac, cmap="Blues", vmin=0.0, vmax=1.0)
    names = [class_names[int(i)] for i in kept]
    ax.set_xticks(range(n), names, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(n), names, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    if n <= 30:
        for i in range(n):
            for j in range(n):
                if sub[i, j]:
                    colour = "white" if frac[i, j] > 0.5 else "black"
                    ax.text(j, i, str(int(sub[i, j])), ha="center", va="center", fontsize=7, color=colour)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="fraction of true class")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    _save_figure(fig, path, dpi)
    return [int(i) for i in kept]


def plot_ne_per_landmark(
    results: Mapping[str, NERow],
    path: str | Path,
    *,
    figsize: tuple[float, float] = (8.0, 4.0),
    dpi: int = 100,
    title: str | None = None,
) -> None:
    """Grouped bar chart of NE per landmark (and Avg.), one bar colour per method; NaN values draw no bar.

    Args:
        results: name -> NE values, as accepted by :func:`~cml.train.result_tables.ne_table_markdown`.
        path: the PNG to write (``figsize * dpi`` pixels).
        figsize: inches ``(w, h)``.
        dpi: pixels per inch.
        title: optional figure title.
    """
    if not results:
        raise ValueError("plot_ne_per_landmark: no result to plot")
    values = {name: np.array(ne_row_values(name, row)) for name, row in results.items()}
    groups = np.arange(NUM_LANDMARKS + 1)
    width = 0.8 / len(values)
    fig = Figure(figsize=figsize)
    ax = fig.add_subplot()
    for i, (name, vals) in enumerate(values.items()):
        ok = np.isfinite(vals)
        ax.bar(groups[ok] - 0.4 + (i + 0.5) * width, vals[ok], width, label=name)
    ax.set_xticks(groups, [*LANDMARK_SHORT, "Avg."])
    ax.set_ylabel("normalized error")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    _save_figure(fig, path, dpi)


def plot_loss_curves(
    history: Mapping[str, Sequence[tuple[int, float]]],
    path: str | Path,
    *,
    figsize: tuple[float, float] = (7.0, 4.0),
    dpi: int = 100,
    logy: bool = False,
    title: str | None = None,
) -> None:
    """Loss curves: ``history[name]`` is a list of ``(step, value)``; one line per name, empty series skipped.

    Args:
        history: series name (e.g. ``"train/total"``, ``"val/landmarks"``) -> ``(step, value)`` pairs.
        path: the PNG to write (``figsize * dpi`` pixels).
        figsize: inches ``(w, h)``.
        dpi: pixels per inch.
        logy: logarithmic y axis.
        title: optional figure title.

    Raises:
        ValueError: when every series is empty or a point is not a ``(step, value)`` pair.
    """
    fig = Figure(figsize=figsize)
    ax = fig.add_subplot()
    drawn = 0
    for name, points in history.items():
        if not points:
            continue
        arr = np.asarray(points, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ValueError(f"plot_loss_curves: history[{name!r}] must be (step, value) pairs, got {arr.shape}")
        ax.plot(arr[:, 0], arr[:, 1], label=name, marker="." if len(arr) < 30 else None)
        drawn += 1
    if not drawn:
        raise ValueError("plot_loss_curves: every series in history is empty")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    _save_figure(fig, path, dpi)


# --------------------------------------------------------------------------------------------------- overlays


def _fit_tile(image: np.ndarray, tile: int) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Letterbox an (H, W, 3) image into a (tile, tile, 3) canvas -> (canvas, scale, (x offset, y offset))."""
    h, w = image.shape[:2]
    scale = tile / max(h, w)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    resized = image if (nw, nh) == (w, h) else cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA)
    canvas = np.full((tile, tile, 3), 32, np.uint8)
    ox, oy = (tile - nw) // 2, (tile - nh) // 2
    canvas[oy : oy + nh, ox : ox + nw] = resized
    return canvas, scale, (ox, oy)


def _put_text(img: np.ndarray, text: str, org: tuple[int, int], max_w: int, colour: tuple[int, int, int]) -> None:
    """Draw ASCII text at ``org`` (bottom-left), cut to ``max_w`` pixels with a trailing ".." when too long."""
    text = text.encode("ascii", "replace").decode("ascii")
    fitted = text
    while fitted and cv2.getTextSize(fitted, _FONT, 0.45, 1)[0][0] > max_w:
        text = text[:-1]
        fitted = text + ".."
    cv2.putText(img, fitted, org, _FONT, 0.45, colour, 1, cv2.LINE_AA)


def _legend(width: int) -> np.ndarray:
    """(h, width, 3) legend strip: one swatch per landmark colour with its short name, then the marker key."""
    per_row = max(1, width // _LEGEND_ENTRY_W)
    n_rows = math.ceil(NUM_LANDMARKS / per_row) + 1
    strip = np.full((n_rows * _LEGEND_ROW_H + 4, width, 3), 255, np.uint8)
    black = (0, 0, 0)
    for k, (name, colour) in enumerate(zip(LANDMARK_SHORT, LANDMARK_COLORS_RGB, strict=True)):
        x = 8 + (k % per_row) * _LEGEND_ENTRY_W
        y = 4 + (k // per_row) * _LEGEND_ROW_H + _LEGEND_ROW_H // 2
        cv2.circle(strip, (x + 6, y), 6, colour, -1, cv2.LINE_AA)
        _put_text(strip, name, (x + 16, y + 5), _LEGEND_ENTRY_W - 18, black)
    y = 4 + (n_rows - 1) * _LEGEND_ROW_H + _LEGEND_ROW_H // 2
    cv2.circle(strip, (14, y), 4, black, -1, cv2.LINE_AA)
    _put_text(strip, "true", (24, y + 5), 60, black)
    cv2.drawMarker(strip, (96, y), black, cv2.MARKER_TILTED_CROSS, 10, 2, cv2.LINE_AA)
    _put_text(strip, "predicted", (106, y + 5), 100, black)
    return strip


def overlay_gallery(
    images: Sequence[np.ndarray],
    pred: np.ndarray,
    true: np.ndarray,
    visible: np.ndarray,
    path: str | Path,
    *,
    cols: int = 4,
    titles: Sequence[str] | None = None,
    tile: int = 256,
) -> np.ndarray:
    """Grid of images with true (filled circles) and predicted (crosses) landmarks joined by a line, plus a legend.

    ``images`` N of (H, W, 3) uint8 RGB; ``pred (N, 8, 2)``, ``true (N, 8, 2)`` pixel ``(x, y)`` in each
    image's own coordinates; ``visible (N, 8)``. Only visible landmarks are drawn (the ones the NE counts),
    each in its colour from :data:`LANDMARK_COLORS_RGB`. Every image is letterboxed into a ``tile`` x ``tile``
    square under a title band of :data:`GALLERY_TITLE_H` pixels (its title, or its index); the legend strip
    goes below the grid. An image of exactly ``tile`` x ``tile`` pixels keeps its scale, so its landmark
    (x, y) lands at canvas (col * tile + x, row * (tile + GALLERY_TITLE_H) + GALLERY_TITLE_H + y).

    Args:
        images: N RGB images.
        pred: (N, 8, 2) predicted pixel coordinates (non-finite ones are not drawn).
        true: (N, 8, 2) ground-truth pixel coordinates.
        visible: (N, 8) mask, non-zero where the ground truth is visible.
        path: the PNG to write.
        cols: images per row.
        titles: optional N titles.
        tile: side of each image square in pixels.

    Returns:
        The gallery, (rows * (tile + GALLERY_TITLE_H) + legend height, min(cols, N) * tile, 3) uint8 RGB.

    Raises:
        ValueError: for an empty or malformed input; OSError when the PNG cannot be written.
    """
    n = len(images)
    if n == 0:
        raise ValueError("overlay_gallery: no image")
    p, t, vis = np.asarray(pred, np.float64), np.asarray(true, np.float64), np.asarray(visible) != 0
    for name, arr in (("pred", p), ("true", t)):
        if arr.shape != (n, NUM_LANDMARKS, 2):
            raise ValueError(f"overlay_gallery: {name} must be (N, 8, 2) = ({n}, 8, 2), got {arr.shape}")
    if vis.shape != (n, NUM_LANDMARKS):
        raise ValueError(f"overlay_gallery: visible must be (N, 8) = ({n}, 8), got {vis.shape}")
    if titles is not None and len(titles) != n:
        raise ValueError(f"overlay_gallery: {len(titles)} titles for {n} images")
    if cols < 1 or tile < 16:
        raise ValueError(f"overlay_gallery: cols must be >= 1 and tile >= 16, got cols={cols}, tile={tile}")
    ncols = min(cols, n)
    nrows = math.ceil(n / ncols)
    cell_h = tile + GALLERY_TITLE_H
    grid = np.full((nrows * cell_h, ncols * tile, 3), 255, np.uint8)
    radius = max(3, tile // 64)
    for i, image in enumerate(images):
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8 or 0 in img.shape:
            raise ValueError(f"overlay_gallery: images[{i}] must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
        canvas, scale, (ox, oy) = _fit_tile(img, tile)
        canvas = np.ascontiguousarray(canvas)
        drawn = []
        for k in (int(j) for j in np.flatnonzero(vis[i])):
            if not np.all(np.isfinite(t[i, k])):
                continue
            colour = LANDMARK_COLORS_RGB[k]
            tp = (round(t[i, k, 0] * scale + ox), round(t[i, k, 1] * scale + oy))
            pp = None
            if np.all(np.isfinite(p[i, k])) and np.all(np.abs(p[i, k]) < 1e6):
                pp = (round(p[i, k, 0] * scale + ox), round(p[i, k, 1] * scale + oy))
                cv2.line(canvas, tp, pp, colour, 1, cv2.LINE_AA)
            drawn.append((tp, pp, colour))
        for _, pp, colour in drawn:  # crosses above the lines ...
            if pp is not None:
                cv2.drawMarker(canvas, pp, colour, cv2.MARKER_TILTED_CROSS, 3 * radius, 2, cv2.LINE_AA)
        for tp, _, colour in drawn:  # ... and the true landmarks on top of everything
            cv2.circle(canvas, tp, radius + 1, (255, 255, 255), 1, cv2.LINE_AA)
            cv2.circle(canvas, tp, radius, colour, -1, cv2.LINE_AA)
        r, c = divmod(i, ncols)
        y0, x0 = r * cell_h, c * tile
        grid[y0 : y0 + GALLERY_TITLE_H, x0 : x0 + tile] = 40
        label = titles[i] if titles is not None else f"#{i}"
        _put_text(grid, label, (x0 + 4, y0 + GALLERY_TITLE_H - 8), tile - 8, (255, 255, 255))
        grid[y0 + GALLERY_TITLE_H : y0 + cell_h, x0 : x0 + tile] = canvas
    out = np.concatenate([grid, _legend(grid.shape[1])], axis=0)
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(target), cv2.cvtColor(out, cv2.COLOR_RGB2BGR)):
        raise OSError(f"overlay_gallery: could not write {target}")
    return out
