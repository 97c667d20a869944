"""Ground-truth evaluation of the fold detectors (``cml-eval-folds``) and their robustness on real captures.

Synthetic benchmark (scenes of :mod:`cml.classic.folds.scenes`, every metric on the table plane, in metres):

- angular error: angle between the detected unfold direction (pick towards place) and the true one (degrees),
  and the shares of scenes where it is at most ``DIRECTION_OK_DEG`` (20 deg) and ``DIRECTION_WIDE_DEG`` (45 deg);
- crease edge: the chosen polygon edge lies along the true crease (within ``CREASE_ANGLE_DEG`` of the true fold
  line, its midpoint within ``CREASE_DIST_PX`` of that line and of the flap): the candidate-selection step was
  right, whatever the pick and place did with it;
- pick on flap: the pick pixel lies on the material moved by the last fold;
- place error: distance from the place point to where the picked point belongs, i.e. the pick reflected across
  the true fold line (millimetres);
- success: the simulated unfold restores at least 0.9 IoU with the unfolded garment. The simulation reflects
  the true flap about the perpendicular bisector of pick and place (the line a pick-and-place folds about) when
  the pick is on the flap; a pick off the flap grasps the lower layer and moves nothing. This is strict: a
  direction 5-20 deg off the truth already fails on most flaps, so the next two columns grade the near misses;
- IoU after unfold, and its gain over doing nothing on the same scene (median; negative: the move made it worse).

Rows per scene type (random-angle folds and the ``*_axis`` folds along a garment axis), per cloth thickness, and
per fold geometry (``random`` / ``axis``).

Rows: the paper's method, the improved variant, do-nothing (the folded garment as it is), and the paper's method
with oracle segmentation (true garment mask and flap instead of steps 1-2); the improved variant with the same
oracle is listed for reference. 95 % confidence intervals: Wilson for proportions, percentile bootstrap for
medians.

Real captures (when ``cml.paths.shared_data_root()`` holds them): the UC3M textiles and the CTU folded pants,
depth only (their RGB is not registered to the depth), checked for a pick and a place on the table, drawn into a
gallery; on the CTU sample the chosen direction is compared with the annotated fold lines.

Usage::

    cml-eval-folds --out outputs/folds --n 30
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from cml.classic.folds.config import FoldConfig, improved_config, paper_config
from cml.classic.folds.improved import detect_folds_improved
from cml.classic.folds.paper import detect_folds_paper
from cml.classic.folds.preprocess import polygon_edges
from cml.classic.folds.result import FoldDetection, draw_detection
from cml.classic.folds.scenes import SCENE_TYPES, FoldScene, generate_scene, reflect_raster
from cml.classic.report import (
    Column,
    interval_table,
    json_safe,
    median_with_interval,
    montage,
    rate_with_interval,
    replace_block,
    write_png,
)
from cml.markdown import markdown_table
from cml.metrics import iou

SUCCESS_IOU = 0.9
#: An unfold direction within this angle of the truth counts as right in the ``direction_ok`` column (degrees).
DIRECTION_OK_DEG = 20.0
#: The wider direction band of the ``direction_45`` column (degrees).
DIRECTION_WIDE_DEG = 45.0
#: The chosen polygon edge is the true crease edge when it is within this angle of the true fold line (degrees) ...
CREASE_ANGLE_DEG = 10.0
#: ... and its midpoint within this distance of the true fold line and of the flap (pixels).
CREASE_DIST_PX = 8.0
METHODS: tuple[str, ...] = ("paper", "improved", "do-nothing", "paper+oracle", "improved+oracle")


# ------------------------------------------------------------------------------------------------- metrics
def _on(mask: np.ndarray, p: np.ndarray) -> bool:
    x, y = int(round(float(p[0]))), int(round(float(p[1])))
    return 0 <= y < mask.shape[0] and 0 <= x < mask.shape[1] and bool(mask[y, x])


def simulate_unfold(scene: FoldScene, pick_px: np.ndarray, place_px: np.ndarray) -> np.ndarray:
    """Table-raster silhouette after moving ``pick_px`` to ``place_px`` (both image pixels ``(x, y)``).

    A pick on the true flap reflects the whole flap about the perpendicular bisector of pick and place (on the
    table plane); a pick elsewhere moves nothing. Returns (Hr, Wr) bool.
    """
    folded = scene.count_folded > 0
    if not _on(scene.flap, pick_px):
        return folded
    p, q = scene.pixel_to_table(np.stack([pick_px, place_px]))
    move = q - p
    dist = float(np.linalg.norm(move))
    if dist < 1e-6:
        return folded
    normal = move / dist
    mid_px = scene.table_to_raster(0.5 * (p + q))[0]
    moved = reflect_raster((scene.count_flap > 0).astype(np.uint8), mid_px, normal) > 0
    return ((scene.count_folded - scene.count_flap) > 0) | moved


def undirected_angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between two lines with directions ``u`` and ``v`` (degrees in [0, 90])."""
    c = abs(float(u @ v)) / max(float(np.linalg.norm(u) * np.linalg.norm(v)), 1e-12)
    return math.degrees(math.acos(min(1.0, c)))


def edge_on_crease(scene: FoldScene, edge_px: np.ndarray) -> bool:
    """Whether a polygon edge ``(2, 2)`` (two image points) lies along the scene's true crease.

    Within ``CREASE_ANGLE_DEG`` of the true fold line, with its midpoint within ``CREASE_DIST_PX`` of the line and
    of the flap (the fold line runs on beyond the garment; the crease is where the flap meets it).
    """
    a, b = np.asarray(edge_px, np.float64)
    p0, p1 = scene.fold_line_px.astype(np.float64)
    tangent = (p1 - p0) / max(float(np.linalg.norm(p1 - p0)), 1e-12)
    if undirected_angle_deg(b - a, tangent) > CREASE_ANGLE_DEG:
        return False
    mid = 0.5 * (a + b)
    if abs(float((mid - p0) @ np.array([-tangent[1], tangent[0]]))) > CREASE_DIST_PX:
        return False
    to_flap = cv2.distanceTransform((~scene.flap).astype(np.uint8), cv2.DIST_L2, 3)
    h, w = scene.flap.shape
    x, y = int(np.clip(round(mid[0]), 0, w - 1)), int(np.clip(round(mid[1]), 0, h - 1))
    return bool(to_flap[y, x] <= CREASE_DIST_PX)


def chosen_edge(det: FoldDetection) -> np.ndarray:
    """(2, 2) end points of the polygon edge a detection chose."""
    a, b = polygon_edges(det.polygon)
    edge = det.paths[det.chosen].edge
    return np.stack([a[edge], b[edge]])


def score_detection(
    scene: FoldScene, pick_px: np.ndarray | None, place_px: np.ndarray | None, edge_px: np.ndarray | None = None
) -> dict[str, float]:
    """Metrics of one pick-and-place (``None`` for do-nothing) on one scene.

    Args:
        scene: the ground truth.
        pick_px: (2,) pick pixel, or ``None`` for do-nothing.
        place_px: (2,) place pixel, or ``None``.
        edge_px: optional (2, 2) polygon edge the detector chose (``crease_edge`` is NaN without it).

    Returns:
        ``angle_deg`` (NaN for do-nothing), ``crease_edge`` (0/1, NaN when not given), ``pick_on_flap`` (0/1),
        ``place_error_mm`` (NaN for do-nothing), ``iou`` after the simulated unfold, ``iou_gain`` (``iou`` minus
        the do-nothing IoU of the scene), ``success`` (0/1).
    """
    unfolded = scene.count_unfolded > 0
    nothing = iou(scene.count_folded > 0, unfolded)
    crease = math.nan if edge_px is None else float(edge_on_crease(scene, edge_px))
    if pick_px is None or place_px is None:
        return {"angle_deg": math.nan, "crease_edge": crease, "pick_on_flap": 0.0, "place_error_mm": math.nan,
                "iou": nothing, "iou_gain": 0.0, "success": float(nothing >= SUCCESS_IOU)}  # fmt: skip
    p, q = scene.pixel_to_table(np.stack([pick_px, place_px]))
    move = q - p
    n = scene.unfold_dir_m
    cos = float(move @ n) / max(float(np.linalg.norm(move)), 1e-12)
    angle = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
    target = p - 2.0 * float((p - scene.fold_point_m) @ n) * n
    value = iou(simulate_unfold(scene, pick_px, place_px), unfolded)
    return {
        "angle_deg": angle,
        "crease_edge": crease,
        "pick_on_flap": float(_on(scene.flap, pick_px)),
        "place_error_mm": float(np.linalg.norm(q - target)) * 1e3,
        "iou": value,
        "iou_gain": value - nothing,
        "success": float(value >= SUCCESS_IOU),
    }


# ------------------------------------------------------------------------------------------------ benchmark
Detector = Callable[[FoldScene], FoldDetection | None]


def detectors(paper: FoldConfig | None = None, improved: FoldConfig | None = None) -> dict[str, Detector]:
    """The evaluated rows: name -> function of a scene returning a detection (``None`` = do nothing)."""
    pc = paper or paper_config()
    ic = improved or improved_config()
    return {
        "paper": lambda s: detect_folds_paper(s.depth_mm, s.rgb, pc),
        "improved": lambda s: detect_folds_improved(s.depth_mm, s.rgb, ic),
        "do-nothing": lambda s: None,
        "paper+oracle": lambda s: detect_folds_paper(s.depth_mm, s.rgb, pc, oracle_garment=s.garment,
                                                     oracle_flap=s.flap),  # fmt: skip
        "improved+oracle": lambda s: detect_folds_improved(s.depth_mm, s.rgb, ic, oracle_garment=s.garment,
                                                           oracle_flap=s.flap),  # fmt: skip
    }


def run_benchmark(
    n: int, seed: int = 0, scene_types: Sequence[str] | None = None, methods: Sequence[str] = METHODS
) -> list[dict[str, Any]]:
    """Score every method on ``n`` scenes of each type: one record per (scene, method)."""
    types = list(scene_types or SCENE_TYPES)
    dets = detectors()
    unknown = [m for m in methods if m not in dets]
    if unknown:
        raise ValueError(f"run_benchmark: unknown methods {unknown}; known: {list(dets)}")
    records: list[dict[str, Any]] = []
    for scene_type in types:
        for index in range(n):
            scene = generate_scene(scene_type, index, seed)
            for method in methods:
                t0 = time.perf_counter()
                det = dets[method](scene)
                ms = (time.perf_counter() - t0) * 1e3
                if det is None:
                    metrics = score_detection(scene, None, None)
                else:
                    metrics = score_detection(scene, det.pick, det.place, chosen_edge(det))
                records.append({"scene_type": scene_type, "index": index, "garment": scene.garment_kind,
                                "geometry": SCENE_TYPES[scene_type].geometry, "fold": scene.extras["fold"],
                                "thickness_mm": round(scene.thickness_m * 1e3, 3), "tilt_deg": scene.tilt_deg,
                                "method": method, "ms": ms, **metrics})  # fmt: skip
    return records


def summarise(records: Sequence[dict[str, Any]], key: str = "scene_type") -> list[dict[str, Any]]:
    """Rows of medians, proportions and their 95 % intervals per (``key`` value, method), plus ``all``."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault((str(r[key]), str(r["method"])), []).append(r)
        groups.setdefault(("all", str(r["method"])), []).append(r)
    rows = []
    for (group, method), rs in groups.items():
        row: dict[str, Any] = {key: group, "method": method, "n": len(rs)}
        for name in ("angle_deg", "place_error_mm", "iou", "iou_gain"):
            row[name], row[name + "_ci"] = median_with_interval([float(r[name]) for r in rs])
        angles = np.array([float(r["angle_deg"]) for r in rs])
        for name, limit in (("direction_ok", DIRECTION_OK_DEG), ("direction_45", DIRECTION_WIDE_DEG)):
            row[name], row[name + "_ci"] = rate_with_interval(np.where(np.isfinite(angles), angles <= limit, np.nan))
        for name in ("crease_edge", "pick_on_flap", "success"):
            row[name], row[name + "_ci"] = rate_with_interval([float(r[name]) for r in rs])
        rows.append(row)
    order = {m: i for i, m in enumerate(METHODS)}
    return sorted(rows, key=lambda r: (str(r[key]) == "all", str(r[key]), order.get(str(r["method"]), 99)))


def summary_table(rows: Sequence[dict[str, Any]], key: str = "scene_type") -> str:
    """The summary as a Markdown table (medians / percentages with 95 % intervals in brackets), ending with a
    newline."""
    columns = [
        Column(key, key),
        Column("method", "method"),
        Column("n", "n", align="right"),
        Column("angle error ° (median)", "angle_deg", 1.0, 1),
        Column(f"direction ≤ {DIRECTION_OK_DEG:.0f}° %", "direction_ok", 100, 0),
        Column(f"direction ≤ {DIRECTION_WIDE_DEG:.0f}° %", "direction_45", 100, 0),
        Column("crease edge chosen %", "crease_edge", 100, 0),
        Column("pick on flap %", "pick_on_flap", 100, 0),
        Column("place error mm (median)", "place_error_mm", 1.0, 1),
        Column(f"success % (IoU ≥ {SUCCESS_IOU})", "success", 100, 0),
        Column("IoU after unfold (median)", "iou", 1.0, 2),
        Column("IoU gain over do-nothing (median)", "iou_gain", 1.0, 2),
    ]
    return interval_table(rows, columns)


# --------------------------------------------------------------------------------------------- real captures
def _inside(mask: np.ndarray, p: np.ndarray) -> bool:
    return _on(mask, p)


def ctu_direction_in_colour(
    det: FoldDetection, polygon_c: np.ndarray, colour_size: tuple[int, int]
) -> tuple[np.ndarray, float]:
    """The detected direction in the CTU colour frame, and how well the two frames line up.

    The Xtion's colour and depth cameras sit side by side with parallel axes, so the frames differ by a scale and
    a shift (no rotation) and a direction carries over unchanged. The returned IoU checks that: the detected
    garment mask, scaled by the square root of the area ratio and moved onto the annotated polygon's centroid,
    against the polygon.

    Returns:
        ``(direction (2,) unit in the colour frame, alignment IoU)``.
    """
    w, h = colour_size
    ann = np.zeros((h, w), np.uint8)
    cv2.fillPoly(ann, [np.round(polygon_c).astype(np.int32)], 1)
    m_d = cv2.moments(det.garment.astype(np.uint8), binaryImage=True)
    m_c = cv2.moments(ann, binaryImage=True)
    scale = math.sqrt(m_c["m00"] / max(m_d["m00"], 1.0))
    c_d = np.array([m_d["m10"], m_d["m01"]]) / max(m_d["m00"], 1.0)
    c_c = np.array([m_c["m10"], m_c["m01"]]) / max(m_c["m00"], 1.0)
    affine = np.array([[scale, 0.0, c_c[0] - scale * c_d[0]], [0.0, scale, c_c[1] - scale * c_d[1]]])
    warped = cv2.warpAffine(det.garment.astype(np.uint8), affine, (w, h), flags=cv2.INTER_NEAREST) > 0
    d = det.direction.astype(np.float64)
    return d / max(float(np.linalg.norm(d)), 1e-12), iou(warped, ann > 0)


def run_real(root: Path, out: Path, tile_px: int = 320, docs: Path | None = None) -> dict[str, Any]:
    """Both detectors on every UC3M capture and the CTU folded pants; gallery PNGs and checks.

    Galleries ``gallery_real_{paper,improved}[_small].png`` under ``out``; with ``docs``, also the documentation's
    ``folds_gallery_real.png`` (improved) and ``folds_gallery_real_paper.png`` there (160 px tiles).

    Returns:
        ``{"captures": [...per capture...], "all_pick_place_on_table": bool, "ctu": {...} | None}``; empty
        ``captures`` when the data is absent.
    """
    uc3m = sorted((root / "uc3m-textiles").glob("*_depth.png"))
    entries: list[tuple[str, Path, Path | None]] = [(p.name[: -len("_depth.png")], p, None) for p in uc3m]
    ctu_yaml = root / "ctu-samples" / "cloA02321.yaml"
    ctu_meta: dict[str, Any] | None = None
    if ctu_yaml.is_file():
        from cml.data.ctu import read_ctu

        ann = read_ctu(ctu_yaml)
        if ann.depth_path is not None:
            entries.append(("ctu_" + ctu_yaml.stem, ann.depth_path, ann.image_path))
            ctu_meta = dict(ann.meta)
    configs = {"paper": paper_config(background="depth"), "improved": improved_config(background="depth")}
    captures: list[dict[str, Any]] = []
    tiles: dict[str, list[np.ndarray]] = {m: [] for m in configs}
    ctu_result: dict[str, Any] | None = None
    for name, depth_path, colour_path in entries:
        depth = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
        if depth is None or depth.dtype != np.uint16 or depth.ndim != 2:
            raise ValueError(f"{depth_path}: expected a 16-bit single-channel depth PNG")
        record: dict[str, Any] = {"name": name}
        for method, cfg in configs.items():
            det = (detect_folds_paper if method == "paper" else detect_folds_improved)(depth, None, cfg)
            ok = _inside(det.table, det.pick) and _inside(det.table, det.place)
            record[method] = {"pick": det.pick.tolist(), "place": det.place.tolist(),
                              "direction": det.direction.tolist(), "on_table": ok,
                              "place_clipped": det.place_clipped, "ms": det.timings_ms["total"]}  # fmt: skip
            fig = draw_detection(det, depth.astype(np.float32) / 1000.0, f"{name[:34]} {method}")
            tiles[method].append(fig)
            if ctu_meta is not None and name.startswith("ctu_"):
                colour = cv2.imread(str(colour_path)) if colour_path else None
                size = (colour.shape[1], colour.shape[0]) if colour is not None else (1280, 1024)
                poly = np.array([[x, y] for _, x, y in ctu_meta["polygon"]])
                d_c, align = ctu_direction_in_colour(det, poly, size)
                lines = ctu_meta.get("fold_lines") or []
                angles = []
                for (x1, y1), (x2, y2) in lines:
                    normal = np.array([-(y2 - y1), x2 - x1])
                    angles.append(undirected_angle_deg(d_c, normal))
                ctu_result = ctu_result or {}
                ctu_result[method] = {"direction_colour": d_c.tolist(), "alignment_iou": align,
                                      "angle_to_fold_normals_deg": angles,
                                      "min_angle_deg": min(angles) if angles else math.nan}  # fmt: skip
        captures.append(record)
    if captures:
        out.mkdir(parents=True, exist_ok=True)
        for method, figs in tiles.items():
            for width, suffix in ((tile_px, ""), (200, "_small")):
                write_png(out / f"gallery_real_{method}{suffix}.png", montage(figs, 6, width))
            if docs is not None:
                name = "folds_gallery_real.png" if method == "improved" else f"folds_gallery_real_{method}.png"
                write_png(docs / name, montage(figs, 6, 160))
    all_ok = all(bool(r[m]["on_table"]) for r in captures for m in configs)
    return {"captures": captures, "all_pick_place_on_table": all_ok, "ctu": ctu_result}


def synthetic_gallery(out: Path, seed: int = 0, docs: Path | None = None) -> None:
    """One scene of each type: the paper's detection, the improved one, and the RGB view with the true flap outline
    (red) and fold line (magenta); ``gallery_synthetic.png`` and a ``_small`` copy under ``out`` (and
    ``folds_gallery_synthetic.png``, 180 px tiles, under ``docs``)."""
    tiles = []
    for scene_type in SCENE_TYPES:
        scene = generate_scene(scene_type, 0, seed)
        depth_m = scene.depth_mm.astype(np.float32) / 1000.0
        for det in (detect_folds_paper(scene.depth_mm, scene.rgb), detect_folds_improved(scene.depth_mm, scene.rgb)):
            tiles.append(draw_detection(det, depth_m, f"{scene_type} {det.method}"))
        gt = scene.rgb.copy()
        edge = cv2.morphologyEx(scene.flap.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
        gt[edge] = (255, 0, 0)
        a, b = scene.fold_line_px
        d = (b - a) / max(float(np.linalg.norm(b - a)), 1e-6) * 800
        cv2.line(gt, tuple(int(v) for v in a - d), tuple(int(v) for v in a + d), (255, 0, 255), 1, cv2.LINE_AA)
        tiles.append(gt)
    out.mkdir(parents=True, exist_ok=True)
    for width, suffix in ((320, ""), (200, "_small")):
        write_png(out / f"gallery_synthetic{suffix}.png", montage(tiles, 3, width))
    if docs is not None:
        write_png(docs / "folds_gallery_synthetic.png", montage(tiles, 3, 180))


def real_summary(real: dict[str, Any]) -> str:
    """The real-capture results as Markdown: captures, on-table check, clipped places, CTU angles table."""
    captures = real["captures"]
    clipped = {m: sum(bool(c[m]["place_clipped"]) for c in captures) for m in ("paper", "improved")}
    lines = [f"Captures: {len(captures)}; every pick and every place on the table: "
             f"{real['all_pick_place_on_table']}; places pulled back onto the table: paper {clipped['paper']}, "
             f"improved {clipped['improved']}.", ""]  # fmt: skip
    ctu = real.get("ctu")
    if isinstance(ctu, dict):
        n_lines = max(len(info["angle_to_fold_normals_deg"]) for info in ctu.values())
        header = ["method", *(f"fold_{i + 1}" for i in range(n_lines)), "alignment IoU"]
        body = [[m, *(f"{a:.1f}°" for a in info["angle_to_fold_normals_deg"]), f"{info['alignment_iou']:.2f}"]
                for m, info in ctu.items()]  # fmt: skip
        lines.append(markdown_table(header, body, align=["none"] + ["right"] * (len(header) - 1)))
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    """``cml-eval-folds``: print the Markdown table; write ``metrics.json``, ``table.md`` and galleries."""
    parser = argparse.ArgumentParser(prog="cml-eval-folds", description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder (metrics.json, table.md, galleries)")
    parser.add_argument("--n", type=int, default=30, help="scenes per scene type (>= 30 for the reported table)")
    parser.add_argument("--seed", type=int, default=0, help="benchmark seed")
    parser.add_argument("--types", nargs="*", default=None, help=f"scene types (default all: {list(SCENE_TYPES)})")
    parser.add_argument("--methods", nargs="*", default=list(METHODS), help="rows to evaluate")
    parser.add_argument("--no-real", action="store_true", help="skip the real captures")
    parser.add_argument("--data-root", type=Path, default=None, help="shared datasets (default cml.paths)")
    parser.add_argument("--docs", type=Path, default=None,
                        help="also rewrite DOCS/folds.md's generated sections and DOCS/folds_gallery_*.png")
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error("--n must be at least 1")
    for t in args.types or []:
        if t not in SCENE_TYPES:
            parser.error(f"unknown scene type {t!r}; known: {list(SCENE_TYPES)}")
    unknown = [m for m in args.methods if m not in METHODS]
    if unknown:
        parser.error(f"unknown method(s) {unknown}; known: {list(METHODS)}")
    if args.data_root is not None and not args.no_real and not args.data_root.is_dir():
        parser.error(f"--data-root {args.data_root} is not a folder (leave it out for the default shared data, "
                     "or pass --no-real)")  # fmt: skip
    t0 = time.perf_counter()
    records = run_benchmark(args.n, args.seed, args.types, args.methods)
    summaries = {key: summarise(records, key) for key in ("scene_type", "thickness_mm", "geometry")}
    table = "\n".join(summary_table(rows, key) for key, rows in summaries.items())
    print(table, end="")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    docs: Path | None = args.docs
    result: dict[str, Any] = {"n_per_type": args.n, "seed": args.seed, "success_iou": SUCCESS_IOU,
                              "by_scene_type": summaries["scene_type"], "by_thickness": summaries["thickness_mm"],
                              "by_geometry": summaries["geometry"], "records": records}  # fmt: skip
    synthetic_gallery(out, args.seed, docs)
    real: dict[str, Any] | None = None
    if not args.no_real:
        from cml.paths import shared_data_root

        root = args.data_root or shared_data_root()
        if root.exists():
            real = run_real(root, out, docs=docs)
            result["real"] = real
            ctu = real.get("ctu")
            print(f"\nreal captures: {len(real['captures'])}, pick and place on the table on every one: "
                  f"{real['all_pick_place_on_table']}")  # fmt: skip
            if isinstance(ctu, dict):
                for method, info in ctu.items():
                    print(f"CTU folded pants, {method}: angle between the unfold direction and the fold-line normals "
                          f"{[round(a, 1) for a in info['angle_to_fold_normals_deg']]} deg "
                          f"(depth-to-colour alignment IoU {info['alignment_iou']:.2f})")  # fmt: skip
        else:
            print(f"\nreal captures skipped: {root} not found", file=sys.stderr)
    (out / "metrics.json").write_text(json.dumps(json_safe(result), indent=1))
    (out / "table.md").write_text(table)
    seconds = time.perf_counter() - t0
    if docs is not None:
        doc = docs / "folds.md"
        command = f"cml-eval-folds --n {args.n} --seed {args.seed}" + (" --no-real" if args.no_real else "")
        header = f"`{command}`: {len(records)} records, {seconds:.0f} s on this machine."
        text = replace_block(doc.read_text(), "folds-synthetic", f"{header}\n\n{table}")
        if real is not None:
            text = replace_block(text, "folds-real", real_summary(real))
        doc.write_text(text)
        print(f"rewrote the generated sections of {doc} and its galleries")
    print(f"\nwrote {out / 'metrics.json'} and {out / 'table.md'} ({seconds:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
