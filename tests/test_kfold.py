"""k-fold fine-tuning: every fold trains without the images it is scored on; the table has the three rows."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_module

from cml.errors import UserError
from cml.train.kfold import fold_names, kfold
from cml.train.train import train
from tests.fixtures import write_inlab_dataset

TINY = ["model.input_size=64", "+model.width_mult=0.125", "train.batch_size=4", "train.num_workers=0",
        "train.val_images=2", "train.max_epochs=1", "train.stage_epochs=null"]  # fmt: skip


def test_folds_partition_the_images_and_are_seeded() -> None:
    names = [f"img_{i:02d}.jpg" for i in range(20)]
    folds = fold_names(names, 5, seed=0)
    assert sorted(n for f in folds for n in f) == sorted(names) and {len(f) for f in folds} == {4}
    assert folds == fold_names(list(reversed(names)), 5, seed=0)  # order of reading does not matter
    assert folds != fold_names(names, 5, seed=1)
    with pytest.raises(UserError, match="kfold.k=1"):
        fold_names(names, 1, seed=0)


@pytest.mark.slow
def test_kfold_leaves_each_fold_out_and_pools_the_held_out_predictions(tmp_path: Path) -> None:
    root = write_inlab_dataset(tmp_path / "data", n=12, size=96)
    with initialize_config_module(config_module="cml.configs", version_base="1.3"):
        start = compose("train", overrides=[f"out_dir={tmp_path / 'start'}", f"data.root={root}",
                                            "data.train_split=train", "data.val_split=val", *TINY])  # fmt: skip
        train(start)
        cfg = compose("train", overrides=[
            "experiment=inlab_finetune", f"data.root={root}", "data.left_right=image", f"out_dir={tmp_path / 'kf'}",
            f"init_checkpoint={tmp_path / 'start' / 'checkpoints' / 'best.pt'}", "kfold.k=3", *TINY,
            "train.batch_size=2",
        ])  # fmt: skip
    metrics = kfold(cfg)
    assert set(metrics["rows"]) == {"fine-tuned (k-fold)", "synthetic only", "mean shape of the other folds"}
    assert all(r["n"] == 12 for r in metrics["rows"].values())
    seen: list[str] = []
    for i, fold in enumerate(metrics["folds"]):
        run_cfg = yaml.safe_load((tmp_path / "kf" / f"fold_{i}" / "config.yaml").read_text())
        assert run_cfg["data"]["exclude"] == fold["images"]  # trained without its held-out images
        seen += fold["images"]
    assert len(seen) == len(set(seen)) == 12
    assert json.loads((tmp_path / "kf" / "metrics.json").read_text())["k"] == 3
    # every fold records the weights it started from, and they are the ones the table's "synthetic only" row scores
    fold_init = json.loads((tmp_path / "kf" / "fold_0" / "init.json").read_text())
    assert fold_init["weights_sha256"] == metrics["init_weights_sha256"]
    assert "fine-tuned (k-fold)" in (tmp_path / "kf" / "kfold_table.md").read_text()
