"""Stretching policy speed: the per-step compute of the analysis and the decision beside the simulator's step, and
the full ``cml-eval-manipulation`` grid's wall time.

``python benchmarks/bench_manipulation.py [--onnx model.onnx] [--grid outputs/eval_manipulation]`` prints two
Markdown tables:

* per step (medians over the steps of episodes of a tee from ``folded_hem`` with the flap over, oracle perception, and
  the network when ``--onnx`` is given): virtual view (warp), segmentation + contour, perception, the rest of the
  analysis (landmarks to the table, uncertainties), the policy's decision, their sum, and the simulator's step
  (the pick-and-place plus the next observation) as the baseline;
* the grid: episodes, median episode wall time and the total, read from the ``episodes.jsonl`` the last
  ``cml-eval-manipulation`` run wrote (that run's own measurement; the benchmark does not rerun the grid).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

from cml.markdown import markdown_table
from cml.robot.manipulation.analysis import analyse, garment_contour, make_view, segment_garment
from cml.robot.manipulation.config import load_config
from cml.robot.manipulation.evaluate import OURS, build_world, make_perception, reset_world
from cml.robot.manipulation.policy import check_command, decide
from cml.robot.manipulation.templates import load_templates


def time_steps(onnx: Path | None, seeds: list[int], max_steps: int) -> dict[str, list[float]]:
    config, oracle = load_config(policy=OURS)
    templates = load_templates()
    view = make_view(config)
    out: dict[str, list[float]] = {k: [] for k in ("warp", "contour", "perception", "analysis", "policy", "sim")}
    world = build_world("tee")
    ws = world.workspace
    bounds = (np.asarray(ws.min_xyz_m[:2]), np.asarray(ws.max_xyz_m[:2]))
    try:
        for seed in seeds:
            reset_world(world, "folded_hem", seed, flap="over")
            perception = make_perception(onnx, oracle, config, seed, sorted(templates))
            rng = np.random.default_rng(seed)
            obs = world.observe(config.camera)
            for _ in range(max_steps):
                t0 = time.perf_counter()
                h = view.from_camera(obs.intrinsics, obs.extrinsics)
                img = cv2.warpPerspective(obs.rgb, h, view.size_px, flags=cv2.INTER_LINEAR)
                t1 = time.perf_counter()
                contour = garment_contour(segment_garment(img, config.segment_threshold))
                x, y, w, hh = cv2.boundingRect(contour.astype(np.int32))
                t2 = time.perf_counter()
                perception.perceive(img, np.array([x, y, x + w, y + hh], np.float64), obs, h)
                t3 = time.perf_counter()
                a = analyse(obs, perception, config)  # the whole analysis again, for the remainder's share
                t4 = time.perf_counter()
                d = decide(a, templates, config, rng, bounds)
                t5 = time.perf_counter()
                out["warp"].append(t1 - t0)
                out["contour"].append(t2 - t1)
                out["perception"].append(t3 - t2)
                out["analysis"].append(max(0.0, (t4 - t3) - (t3 - t0)))
                out["policy"].append(t5 - t4)
                if d.mode not in ("place", "stretch", "recentre"):
                    break
                pick, place = check_command(d, config)
                t6 = time.perf_counter()
                world.pick_place(pick, place, config.lift_m if d.mode == "place" else config.stretch_lift_m)
                obs = world.observe(config.camera)
                out["sim"].append(time.perf_counter() - t6)
    finally:
        world.close()
    return out


def step_table(rows: dict[str, dict[str, list[float]]]) -> str:
    header = ["perception", "virtual view ms", "contour ms", "perception ms", "rest of analysis ms", "policy ms",
              "per-step compute ms", "simulator step ms (baseline)", "compute / sim step"]  # fmt: skip
    body = []
    for name, t in rows.items():
        med = {k: 1000 * statistics.median(v) for k, v in t.items() if v}
        compute = sum(med[k] for k in ("warp", "contour", "perception", "analysis", "policy"))
        body.append([name, *(f"{med[k]:.2f}" for k in ("warp", "contour", "perception", "analysis", "policy")),
                     f"{compute:.1f}", f"{med['sim']:.0f}", f"{compute / med['sim']:.3f}"])  # fmt: skip
    return markdown_table(header, body, title="Per step (medians)")


def grid_table(folder: Path) -> str:
    path = folder / "episodes.jsonl"
    if not path.is_file():
        return f"(no grid run in {folder}: run cml-eval-manipulation --out {folder})\n"
    recs = [json.loads(line) for line in path.read_text().splitlines()]
    walls = [r["wall_s"] for r in recs]
    sims = [r["sim_s"] for r in recs]
    ratio = statistics.median(walls) / statistics.median(sims)
    rows = [[str(len(recs)), f"{statistics.median(walls):.1f}", f"{sum(walls) / 60:.1f}",
             f"{statistics.median(sims):.1f}", f"{ratio:.2f}"]]  # fmt: skip
    header = ["episodes", "median episode wall s", "sum of episode wall times, min",
              "median simulated s (reset + episode)", "wall / simulated"]  # fmt: skip
    return markdown_table(header, rows, title=f"Full grid ({path})")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--onnx", type=Path, default=None)
    p.add_argument("--grid", type=Path, default=Path("outputs/eval_manipulation"))
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=8)
    args = p.parse_args()
    rows = {"oracle": time_steps(None, args.seeds, args.steps)}
    if args.onnx is not None:
        rows[f"network ({args.onnx.name})"] = time_steps(args.onnx, args.seeds, args.steps)
    print(step_table(rows))
    print(grid_table(args.grid))


if __name__ == "__main__":
    main()
