"""Speed of the fold detectors: median milliseconds per 640x480 frame, per stage and in total.

Both detectors run in the same process on the same frames: synthetic scenes of every type (depth + registered
RGB, HSV background) and, when present, the real UC3M captures (depth only). Prints a Markdown table of medians
and the ratio paper / improved.

    .venv/bin/python benchmarks/bench_folds.py [--scenes 21] [--repeats 3]
"""

from __future__ import annotations

import argparse
import platform
from collections.abc import Callable

import cv2
import numpy as np

from cml.classic.folds import SCENE_TYPES, generate_scene, improved_config, paper_config
from cml.classic.folds.improved import detect_folds_improved
from cml.classic.folds.paper import detect_folds_paper
from cml.classic.folds.result import FoldDetection
from cml.paths import shared_data_root

PAPER_STAGES = ("background", "polygon", "heightmap", "watershed", "paths", "pick_place")
IMPROVED_STAGES = ("background", "polygon", "heightmap", "layers", "crease", "pick_place")

Frame = tuple[str, np.ndarray, np.ndarray | None]


def frames(n_scenes: int) -> list[Frame]:
    """``(source, depth, rgb or None)``: synthetic scenes cycling through the random-fold types (the frames every
    earlier run of this benchmark timed), then the real captures."""
    types = [name for name, spec in SCENE_TYPES.items() if not spec.axis]
    out: list[Frame] = []
    for i in range(n_scenes):
        s = generate_scene(types[i % len(types)], i // len(types), seed=100)
        out.append(("synthetic", s.depth_mm, s.rgb))
    root = shared_data_root() / "uc3m-textiles"
    for p in sorted(root.glob("*_depth.png")) if root.is_dir() else []:
        depth = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if depth is not None and depth.shape == (480, 640):
            out.append(("uc3m", depth, None))
    return out


def time_method(
    run: Callable[[np.ndarray, np.ndarray | None], FoldDetection], data: list[Frame], repeats: int
) -> dict[str, dict[str, list[float]]]:
    """Per source (and ``all``): stage -> list of milliseconds over frames x repeats."""
    out: dict[str, dict[str, list[float]]] = {}
    for _ in range(repeats):
        for source, depth, rgb in data:
            ms = run(depth, rgb).timings_ms
            for key in (source, "all"):
                bucket = out.setdefault(key, {})
                for stage, value in ms.items():
                    bucket.setdefault(stage, []).append(value)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=int, default=21, help="synthetic frames (cycling through scene types)")
    parser.add_argument("--repeats", type=int, default=3, help="passes over all frames")
    args = parser.parse_args()
    data = frames(args.scenes)
    cv2.setNumThreads(1)
    paper_hsv, paper_depth = paper_config(), paper_config(background="depth")
    impr_hsv, impr_depth = improved_config(), improved_config(background="depth")

    def paper(depth: np.ndarray, rgb: np.ndarray | None) -> FoldDetection:
        return detect_folds_paper(depth, rgb, paper_hsv if rgb is not None else paper_depth)

    def improved(depth: np.ndarray, rgb: np.ndarray | None) -> FoldDetection:
        return detect_folds_improved(depth, rgb, impr_hsv if rgb is not None else impr_depth)

    for depth, rgb in [(d, r) for _, d, r in data[:2]]:  # warm-up (imports, allocator, OpenCV init)
        paper(depth, rgb), improved(depth, rgb)
    t_paper = time_method(paper, data, args.repeats)
    t_impr = time_method(improved, data, args.repeats)
    counts = {src: sum(1 for s, _, _ in data if s == src) for src in {s for s, _, _ in data}}
    cpu = platform.processor() or platform.machine()
    print(f"fold detection, 640x480 frames: {counts} x {args.repeats} repeats; cv2.setNumThreads(1); {cpu}, "
          f"numpy {np.__version__}, OpenCV {cv2.__version__}\n")  # fmt: skip
    print("| frames | stage (paper / improved) | paper ms | improved ms | paper / improved |")
    print("|---|---|---:|---:|---:|")
    for source in ["all", *sorted(counts)]:
        rows = list(zip(PAPER_STAGES, IMPROVED_STAGES, strict=True)) + [("total", "total")]
        for sp, si in rows:
            mp = float(np.median(t_paper[source][sp]))
            mi = float(np.median(t_impr[source][si]))
            name = sp if sp == si else f"{sp} / {si}"
            bold = "**" if sp == "total" else ""
            print(f"| {source} | {bold}{name}{bold} | {bold}{mp:.1f}{bold} | {bold}{mi:.1f}{bold} | {mp / mi:.2f} |")


if __name__ == "__main__":
    main()
