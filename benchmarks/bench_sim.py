"""Garment-world speed: physics, rendering, synthetic data, a 20-step pick-place episode.

``python benchmarks/bench_sim.py`` prints Markdown tables of medians over repeats, with ratios against a baseline
measured in the same process:

* physics: wall seconds per simulated second of a lift-and-drop (tee, towel; two mesh spacings), self-collision
  on, against the same run with self-collision off;
* rendering: ms per frame (RGB only, and a full observation with depth, mask and ray-cast visibility) at two
  sizes, against RGB only at 640x480;
* ``cml-synth``: samples per minute per mode (one process, 640x480, JPEG, all files written), against geometric;
* episode: 20 x (observe + pick_place) on a tee from ``folded_hem``; the target is <= 15 s.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from cml.robot.sim.garments import make_garment
from cml.robot.sim.scene import DEFAULT_CAMERAS, PhysicsConfig
from cml.robot.sim.synth import SynthConfig, generate
from cml.robot.sim.world import GarmentWorld


def median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def lift_and_drop(world: GarmentWorld) -> float:
    """Grasp the vertex nearest the centre, lift 0.3 m, drop, settle; returns simulated seconds."""
    world.reset("flat", settle_s=0.0)
    t0 = world.sim_time_s
    vid = int(np.argmin(np.linalg.norm(world.vertices()[:, :2] - [0.05, 0.05], axis=1)))
    world.grasp(0, vid)
    world.move_grippers({0: world.vertices()[vid] + [0.0, 0.0, 0.3]}, 0.6)
    world.release(0)
    world.step(80)
    return world.sim_time_s - t0


def bench_physics(repeats: int) -> list[str]:
    rows = ["| garment | spacing m | vertices | wall s / sim s, self-collision on | off (baseline) | on / off |",
            "|---|---|---|---|---|---|"]  # fmt: skip
    for kind in ("tee", "towel"):
        for spacing in (0.05, 0.035):
            g = make_garment(kind, spacing_m=spacing)
            ratio = {}
            for selfcollide in (True, False):
                w = GarmentWorld(g, physics=PhysicsConfig(selfcollide=selfcollide))
                sim = lift_and_drop(w)
                ratio[selfcollide] = median_time(partial(lift_and_drop, w), repeats) / sim
                w.close()
            rows.append(f"| {kind} | {spacing} | {g.num_vertices} | {ratio[True]:.2f} | {ratio[False]:.2f} | "
                        f"{ratio[True] / ratio[False]:.2f} |")
    return rows


def bench_render(repeats: int) -> list[str]:
    g = make_garment("tee", spacing_m=0.035)
    rows = ["| frame | size | ms / frame | vs RGB 640x480 |", "|---|---|---|---|"]
    results = []
    for w_px, h_px in ((640, 480), (320, 240)):
        cams = tuple(c.with_size(w_px, h_px) for c in DEFAULT_CAMERAS)
        world = GarmentWorld(g, cameras=cams)
        world.reset("folded_sleeves", settle_s=0.0)
        world.observe("top")  # create the GL context outside the timing
        for label, full in (("RGB + landmark GT", False), ("RGB + depth + mask + landmark GT", True)):
            def frames(world: GarmentWorld = world, full: bool = full) -> None:
                for _ in range(10):
                    world.observe("top", depth=full, mask=full)

            ms = 1000 * median_time(frames, repeats) / 10
            results.append((label, f"{w_px}x{h_px}", ms))
        world.close()
    base = results[0][2]
    rows += [f"| {label} | {size} | {ms:.1f} | {ms / base:.2f} |" for label, size, ms in results]
    return rows


def bench_synth(counts: dict[str, int]) -> list[str]:
    rows = ["| mode | samples | samples / min (1 process, 640x480) | vs geometric |", "|---|---|---|---|"]
    rates = {}
    for mode, n in counts.items():
        with tempfile.TemporaryDirectory() as tmp:
            generate(SynthConfig(out_dir=tmp, count=1, seed=99, mode=mode))  # imports and first context
            t = time.perf_counter()
            generate(SynthConfig(out_dir=str(Path(tmp) / "run"), count=n, seed=1, mode=mode))
            rates[mode] = 60.0 * n / (time.perf_counter() - t)
    for mode, n in counts.items():
        rows.append(f"| {mode} | {n} | {rates[mode]:.0f} | {rates[mode] / rates['geometric']:.2f} |")
    return rows


def episode(steps: int = 20, seed: int = 0) -> tuple[float, float]:
    """20 x (observe top + pick-place of a random visible cloth point 10 cm outwards); returns (wall s, sim s)."""
    rng = np.random.default_rng(seed)
    t = time.perf_counter()
    world = GarmentWorld(make_garment("tee", spacing_m=0.04))
    world.reset("folded_hem")
    sim0 = world.sim_time_s
    for _ in range(steps):
        world.observe("top")
        v = world.vertices()
        reachable = np.flatnonzero(np.abs(v[:, :2]).max(1) < 0.5)
        pick = v[reachable[int(rng.integers(len(reachable)))]]
        out = pick[:2] - v[:, :2].mean(0)  # stretch away from the garment's centre
        out /= max(float(np.linalg.norm(out)), 1e-6)
        place = np.array([*np.clip(pick[:2] + 0.1 * out, -0.5, 0.5), 0.0])
        world.pick_place(pick, place, lift_m=0.08)
    wall = time.perf_counter() - t
    sim = world.sim_time_s - sim0
    world.close()
    return wall, sim


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--geometric", type=int, default=30, help="samples for the geometric synth rate")
    ap.add_argument("--physical", type=int, default=8, help="samples for the physical synth rate")
    ap.add_argument("--realistic", type=int, default=8, help="samples for the realistic synth rate")
    a = ap.parse_args()
    print("## Physics (lift 0.3 m and drop, 0.01 s steps)\n")
    print("\n".join(bench_physics(a.repeats)))
    print("\n## Rendering (top camera, Mesa EGL on CPU)\n")
    print("\n".join(bench_render(a.repeats)))
    print("\n## cml-synth\n")
    print("\n".join(bench_synth({"geometric": a.geometric, "physical": a.physical, "realistic": a.realistic})))
    print("\n## Episode: 20 x (observe + pick_place), tee 0.04 m from folded_hem\n")
    runs = [episode(seed=s) for s in range(a.repeats)]
    wall = statistics.median(r[0] for r in runs)
    sim = statistics.median(r[1] for r in runs)
    print("| wall s (median) | simulated s | target | within target |\n|---|---|---|---|")
    print(f"| {wall:.1f} | {sim:.1f} | <= 15 s | {'yes' if wall <= 15 else 'no'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
