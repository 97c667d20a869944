"""The CPU network learns: it memorises 16 rendered garments (encode -> loss -> decode end to end).

Before the spatial-softmax heatmap loss and the full-width landmark branch this failed: 300 steps left NE 0.42 on
the training images themselves, the masked MSE flat at the targets' energy (all-zero maps).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module
from hydra.utils import instantiate

from cml.metrics import normalized_error
from cml.train.builders import build_model, make_dataset, read_all, select_split


@pytest.mark.slow
def test_cpu_network_memorises_sixteen_synthetic_samples(tmp_path: Path) -> None:
    root = tmp_path / "syn"
    subprocess.run(
        [sys.executable, "-m", "cml.robot.sim.synth", str(root), "--count", "24", "--seed", "0",
         "--size", "320", "240"],
        check=True, capture_output=True,
    )  # fmt: skip
    with initialize_config_module("cml.configs", version_base="1.3"):
        cfg = compose("train", overrides=[f"data.root={root}", f"out_dir={tmp_path / 'run'}", "augment=none"])
    torch.manual_seed(0)
    anns = select_split(read_all(cfg.data), "train")[:16]
    ds = make_dataset(cfg, anns, train=False)
    batch = torch.utils.data.default_collate([ds[i] for i in range(len(anns))])
    model = build_model(cfg).set_stage("landmarks")
    loss_fn = instantiate(cfg.loss)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    for _ in range(300):
        model.train()
        loss = loss_fn(model(batch["image"]), batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        heatmaps = model(batch["image"])["heatmaps"].numpy()
    decoded = ds.codec.decode(heatmaps)
    ne = normalized_error(decoded.positions, batch["landmarks"].numpy(), batch["visible"].numpy() > 0, ds.input_size)
    assert ne.average < 0.03, ne.average
    assert np.isfinite(decoded.covariance).all()
