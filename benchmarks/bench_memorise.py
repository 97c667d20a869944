"""Can the CPU network memorise 16 rendered garments? The diagnosis of why it did not learn, as a table.

Renders 24 garments with ``cml-synth`` (geometric mode, 320 x 240, seed 0), takes the first 16 of the training split
without augmentation and trains the landmark stage of the CPU-size network on that one batch (Adam, lr 1e-3), for
each variant below; then decodes the heatmaps of the same 16 images and prints the NE (a network that learns
reaches ~0), the heatmap term at the start and the end, and the wall time:

* ``before``: Liu & Lu's masked MSE on peak-1 Gaussians, the branch at the network's quarter width (4 channels
  feeding the 8 maps), full-resolution heatmaps: what the project shipped before;
* ``MSE, full-width branch``; ``KL, quarter-width branch``: one change each;
* ``KL, full-width branch``: both;
* ``shipped``: KL, full width, heatmaps at stride 4 with CoordConv channels (the ``small`` configuration now).

Run: ``.venv/bin/python benchmarks/bench_memorise.py [--steps 300]`` (about 5 minutes per variant on one core).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_module
from hydra.utils import instantiate

from cml.metrics import normalized_error
from cml.train.builders import build_model, make_dataset, read_all, select_split

VARIANTS: dict[str, list[str]] = {
    "before: MSE, quarter-width branch, stride 1": [
        "model.heatmap_output=gaussian", "+model.landmark_width_mult=0.25", "+model.heatmap_stride=1",
        "+model.landmark_coords=false", "data.sigma=3.0", "loss.heatmap_weight=10.0",
    ],
    "MSE, full-width branch, stride 1": [
        "model.heatmap_output=gaussian", "+model.heatmap_stride=1", "+model.landmark_coords=false", "data.sigma=3.0",
        "loss.heatmap_weight=10.0",
    ],
    "KL, quarter-width branch, stride 1": [
        "+model.landmark_width_mult=0.25", "+model.heatmap_stride=1", "+model.landmark_coords=false", "data.sigma=3.0",
    ],
    "KL, full-width branch, stride 1": ["+model.heatmap_stride=1", "+model.landmark_coords=false", "data.sigma=3.0"],
    "shipped: KL, full width, stride 4 + CoordConv": [],
}  # fmt: skip


def memorise(root: Path, overrides: list[str], steps: int) -> tuple[float, float, float, float]:
    """(NE on the 16 training images, heatmap term at step 0, at the end, seconds)."""
    with initialize_config_module("cml.configs", version_base="1.3"):
        cfg = compose("train", overrides=[f"data.root={root}", "out_dir=/tmp/unused", "augment=none", *overrides])
    torch.manual_seed(0)
    anns = select_split(read_all(cfg.data), "train")[:16]
    ds = make_dataset(cfg, anns, train=False)
    batch = torch.utils.data.default_collate([ds[i] for i in range(len(anns))])
    model = build_model(cfg).set_stage("landmarks")
    loss_fn = instantiate(cfg.loss)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    start = time.perf_counter()
    terms = []
    for _ in range(steps):
        model.train()
        losses = loss_fn(model(batch["image"]), batch)
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
        terms.append(float(losses["heatmaps"].detach()))
    seconds = time.perf_counter() - start
    model.eval()
    with torch.no_grad():
        heatmaps = model(batch["image"])["heatmaps"].numpy()
    decoded = ds.codec.decode(heatmaps)
    ne = normalized_error(decoded.positions, batch["landmarks"].numpy(), batch["visible"].numpy() > 0, ds.input_size)
    return float(ne.average), terms[0], terms[-1], seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--only", nargs="*", default=None, help="variant names to run (default: all)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "syn"
        subprocess.run([sys.executable, "-m", "cml.robot.sim.synth", str(root), "--count", "24", "--seed", "0",
                        "--size", "320", "240"], check=True, capture_output=True)  # fmt: skip
        print(f"16 rendered garments, no augmentation, {args.steps} Adam steps (lr 1e-3) on that one batch, "
              "1 torch thread\n")
        print("| variant | NE on the 16 images | heatmap term, step 0 | heatmap term, last step | seconds |")
        print("|---|---:|---:|---:|---:|")
        for name, overrides in VARIANTS.items():
            if args.only and name not in args.only:
                continue
            ne, first, last, seconds = memorise(root, overrides, args.steps)
            print(f"| {name} | {ne:.4f} | {first:.4g} | {last:.4g} | {seconds:.0f} |", flush=True)


if __name__ == "__main__":
    main()
