"""Training: config composition, a real 2-step run, exact resume after SIGKILL, atomic checkpoints, torchrun DDP."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import DictConfig, OmegaConf

from cml.errors import UserError
from cml.train import checkpoint as ckpt
from cml.train.config_checks import check_train_config
from cml.train.train import train
from tests.fixtures import write_inlab_dataset

EXPERIMENTS = [
    "demo", "df_none", "df_rotation", "df_elastic", "df_rotation_elastic", "liu_lu_df", "ctu_train", "synthetic_long",
    "inlab_finetune", "ctu_finetune",
]  # fmt: skip
VENV_BIN = Path(sys.executable).parent


def tiny_overrides(root: Path, out: Path, *extra: str) -> list[str]:
    return [
        f"out_dir={out}", f"data.root={root}", "data.train_split=train", "data.val_split=val",
        "model.input_size=64", "+model.width_mult=0.125", "train.batch_size=4", "train.num_workers=0",
        "train.max_epochs=2", "train.val_images=2", *extra,
    ]  # fmt: skip


def compose_cfg(overrides: list[str]) -> DictConfig:
    with initialize_config_module(config_module="cml.configs", version_base="1.3"):
        return compose(config_name="train", overrides=overrides)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_inlab_dataset(tmp_path_factory.mktemp("tiny"), n=12, size=96)


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes(experiment: str) -> None:
    cfg = compose_cfg([f"experiment={experiment}", "out_dir=/tmp/unused"])
    assert cfg.task_name == experiment
    assert cfg.model._target_ == "cml.models.build_model"
    # paper defaults; the CPU runs train faster (lr 1e-3 from scratch, 3e-4 fine-tuning) because they have minutes
    # or an hour, not 50 epochs over 200k images
    cpu_lr = {"demo": 1e-3, "synthetic_long": 1e-3, "inlab_finetune": 3e-4, "ctu_finetune": 3e-4}
    assert cfg.optim.optimizer.lr == pytest.approx(cpu_lr.get(experiment, 2e-4))
    if experiment not in cpu_lr or experiment == "demo":
        assert cfg.optim.scheduler.step_size == 5 and cfg.optim.scheduler.gamma == pytest.approx(0.8)
    # the paper's two stages; the demo trains its second stage on the whole loss (configs/experiment/demo.yaml)
    assert list(cfg.train.stages) == (["landmarks", "all"] if experiment == "demo" else ["landmarks", "whole"])
    if experiment.startswith("df_"):
        assert cfg.model.name == "cml_vgg16_orn" and cfg.model.input_size == 224 and cfg.data.format == "deepfashion"
        assert cfg.train.batch_size == 32 and cfg.train.max_epochs == 50 and cfg.train.early_stopping_patience == 5
        aug = experiment.removeprefix("df_")
        assert (cfg.augment.rotation is not None) == ("rotation" in aug)
        assert (cfg.augment.elastic is not None) == ("elastic" in aug)


def test_two_step_train_writes_checkpoints_and_tensorboard(tiny_data: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    cfg = compose_cfg(tiny_overrides(tiny_data, out, "train.max_steps=2", "train.stages=[landmarks]"))
    result = train(cfg)
    assert result["global_step"] == 2
    # epoch 0 finished (2 steps of 4 = 8 train samples) and was validated
    assert 0 < result["val_ne"] < 2
    state = ckpt.load_checkpoint(out / "checkpoints" / "last.pt")
    assert state["global_step"] == 2 and state["config"]["model"]["name"] == "small"
    events = list((out / "tb").glob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(out / "tb"))
    acc.Reload()
    assert "val/ne_avg" in acc.Tags()["scalars"] and "val/landmarks" in acc.Tags()["images"]
    assert json.loads((out / "data_report.json").read_text())["bad"] == 0
    # the exported model carries the training contract (sigma in heatmap pixels, heatmap size at the model's
    # stride 4), so the robot-side uncertainty uses the same window
    from cml.robot.perception import OnnxLandmarkDetector
    from cml.train.cli import export_main

    assert export_main(["--checkpoint", str(out / "checkpoints" / "last.pt"), "--out", str(tmp_path / "m.onnx")]) == 0
    det = OnnxLandmarkDetector(tmp_path / "m.onnx")
    assert det.input_size == 64 and det.contract.heatmap_size == 16
    assert det.heatmap_sigma == cfg.data.sigma / 4 and det.codec.cov_radius == int(np.ceil(3 * cfg.data.sigma / 4))


def _train_cmd(root: Path, out: Path, *extra: str) -> list[str]:
    return [str(VENV_BIN / "cml-train"), *tiny_overrides(root, out, "train.checkpoint_every_steps=1", *extra)]


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "CML_NO_PROGRESS": "1", "PYTHONUNBUFFERED": "1"}


def test_resume_after_sigkill_is_bitwise_identical(tiny_data: Path, tmp_path: Path) -> None:
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    subprocess.run(_train_cmd(tiny_data, ref), check=True, env=_env(), capture_output=True, timeout=300)
    proc = subprocess.Popen(_train_cmd(tiny_data, cut), env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    last = cut / "checkpoints" / "last.pt"
    killed_at = None
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            state = ckpt.load_checkpoint(last)
        except (ValueError, FileNotFoundError):
            time.sleep(0.02)
            continue
        if state["state"]["step_in_epoch"] == 1 and state["global_step"] >= 3:  # mid-epoch of the 2nd epoch
            proc.send_signal(signal.SIGKILL)
            killed_at = state["global_step"]
            break
        time.sleep(0.02)
    proc.wait(timeout=30)
    assert killed_at is not None, "the run finished before it could be killed mid-epoch"
    assert proc.returncode == -signal.SIGKILL
    done = subprocess.run(_train_cmd(tiny_data, cut, "resume=auto"), env=_env(), capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert "resuming from" in done.stdout
    a = ckpt.load_checkpoint(ref / "checkpoints" / "last.pt")
    b = ckpt.load_checkpoint(last)
    assert a["global_step"] == b["global_step"] == 8
    assert a["model"].keys() == b["model"].keys()
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    for ga, gb in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values(), strict=True):
        assert torch.equal(ga["exp_avg"], gb["exp_avg"])


def test_half_written_checkpoint_is_never_loaded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = tmp_path / "checkpoints"
    good = {"model": {"w": torch.arange(4.0)}, "global_step": 5}
    ckpt.save_checkpoint(d / "epoch_001.pt", good)
    ckpt.save_checkpoint(d / "last.pt", good)
    # a crash in the middle of writing leaves the previous file whole and no temporary behind
    real_save = torch.save

    def crash(obj: object, f: object, *a: object, **k: object) -> None:
        real_save({"partial": torch.zeros(1000)}, f)  # type: ignore[arg-type]
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(KeyboardInterrupt):
        ckpt.save_checkpoint(d / "last.pt", {"model": {"w": torch.zeros(4)}, "global_step": 6})
    monkeypatch.setattr(torch, "save", real_save)
    assert torch.equal(ckpt.load_checkpoint(d / "last.pt")["model"]["w"], torch.arange(4.0))
    assert sorted(p.name for p in d.iterdir()) == ["epoch_001.pt", "last.pt"]
    # a truncated file (copied half-way, disk full) is skipped in favour of the newest whole one
    data = (d / "last.pt").read_bytes()
    ckpt.save_checkpoint(d / "epoch_002.pt", {"model": {"w": torch.ones(4)}, "global_step": 9})
    (d / "epoch_002.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="epoch_002.pt: not a readable checkpoint"):
        ckpt.load_checkpoint(d / "epoch_002.pt")
    found = ckpt.latest_checkpoint(d)
    assert found is not None and found[0].name == "last.pt" and found[1]["global_step"] == 5


@pytest.mark.skipif(not (VENV_BIN / "torchrun").exists(), reason="torchrun not installed")
def test_torchrun_two_processes_match_one_process_gradients(tiny_data: Path, tmp_path: Path) -> None:
    # No batch norm (its statistics are per rank on CPU: SyncBatchNorm is GPU-only) and no dropout, so the global
    # batch defines the gradient exactly.
    common = ["train.max_steps=1", "train.stages=[landmarks]", "+model.batch_norm=false", "+model.dropout=0.0",
              "augment=none"]  # fmt: skip
    one = tmp_path / "one"
    r1 = subprocess.run(
        [str(VENV_BIN / "cml-train"), *tiny_overrides(tiny_data, one, *common, f"train.dump_grads={tmp_path}/g1.pt")],
        env=_env(), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r1.returncode == 0, r1.stderr[-2000:]
    two = tmp_path / "two"
    r2 = subprocess.run(
        [str(VENV_BIN / "torchrun"), "--standalone", "--nproc_per_node=2", "--no-python", str(VENV_BIN / "cml-train"),
         *tiny_overrides(tiny_data, two, *common, f"train.dump_grads={tmp_path}/g2.pt")],
        env=_env(), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r2.returncode == 0, r2.stderr[-3000:]
    g1, g2 = torch.load(tmp_path / "g1.pt"), torch.load(tmp_path / "g2.pt")
    assert g1.keys() == g2.keys() and len(g1) > 10
    worst = max(float((g1[k] - g2[k]).abs().max()) for k in g1)
    assert worst < 1e-5, worst
    assert any(float(g.abs().max()) > 1e-4 for g in g1.values())  # not trivially zero
    # rank 0 alone wrote the checkpoint and the events, and printed what it trained
    assert (two / "checkpoints" / "last.pt").is_file() and len(list((two / "tb").glob("events.*"))) == 1
    assert r2.stdout.count("'global_step': 1.0") == 1 and r2.stdout.count("trained 1 optimizer steps") == 1


def test_corrupt_samples_are_skipped_and_reported(tiny_data: Path, tmp_path: Path) -> None:
    root = tmp_path / "corrupt"
    shutil.copytree(tiny_data, root)
    (root / "images" / "g0000.png").write_bytes(b"not a png")
    lines = (root / "info.csv").read_text().splitlines()
    fields = lines[3].split(",")
    fields[1] = "nan"  # x_1 of the third data row (line 4)
    lines[3] = ",".join(fields)
    (root / "info.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    result = train(compose_cfg(tiny_overrides(root, out, "train.max_steps=2", "train.stages=[landmarks]")))
    report = json.loads((out / "data_report.json").read_text())
    assert report["bad"] == 2 == result["skipped_samples"]
    where = " ".join(e["where"] for e in report["errors"])
    assert "g0000.png" in where and "info.csv:4" in where


def test_train_one_epoch_drives_a_tiny_model_and_stops_at_max_steps(tiny_data: Path, tmp_path: Path) -> None:
    from hydra.utils import instantiate
    from torch.utils.data import DataLoader

    from cml.data.dataset import collate_skip
    from cml.train.builders import build_model, make_dataset, read_all, select_split
    from cml.train.train import LoopSettings, TrainState, train_one_epoch

    cfg = compose_cfg(tiny_overrides(tiny_data, tmp_path / "unused"))
    ds = make_dataset(cfg, select_split(read_all(cfg.data), "train"), train=True)  # 8 samples
    loader = DataLoader(ds, batch_size=4, collate_fn=collate_skip, drop_last=True)
    torch.manual_seed(0)
    model = build_model(cfg)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    before = [p.detach().clone() for p in model.parameters()]
    state = TrainState()
    loss_fn = instantiate(cfg.loss)
    stopped = train_one_epoch(model, loader, optimizer, loss_fn=loss_fn, device=torch.device("cpu"), state=state,
                              loop=LoopSettings(max_steps=1))  # fmt: skip
    assert (stopped.finished, stopped.stop_reason, stopped.steps) == (False, "max_steps", 1)
    assert state.global_step == state.step_in_epoch == 1 and len(state.history["train_loss"]) == 1
    assert any(not torch.equal(a, b) for a, b in zip(before, model.parameters(), strict=True))
    whole = train_one_epoch(model, loader, optimizer, loss_fn=loss_fn, device=torch.device("cpu"),
                            state=TrainState(), loop=LoopSettings())  # fmt: skip
    assert (whole.finished, whole.stop_reason, whole.steps) == (True, "", 2)


def test_checkpoints_are_bounded_and_the_log_says_what_is_kept(
    tiny_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    cfg = compose_cfg(tiny_overrides(tiny_data, out, "train.max_epochs=4", "train.stages=[landmarks]", "augment=none",
                                     "train.early_stopping_patience=0", "train.keep_epochs=2"))  # fmt: skip
    train(cfg)
    names = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert names == ["best.pt", "best_landmarks.pt", "epoch_003.pt", "epoch_004.pt", "last.pt"]
    log = capsys.readouterr().out
    assert "last.pt, best.pt, best_<stage>.pt and the newest 2 epoch_NNN.pt (train.keep_epochs)" in log
    assert "trained 8 optimizer steps x batch 4 = 32 samples (8 training samples, 4 epochs" in log


def test_prune_epoch_checkpoints_keeps_the_newest_and_never_last_or_best(tmp_path: Path) -> None:
    names = ["epoch_009.pt", "epoch_010.pt", "epoch_1000.pt", "epoch_011.pt", "last.pt", "best.pt", "best_whole.pt"]
    for name in names:
        (tmp_path / name).write_bytes(b"x")
    deleted = ckpt.prune_epoch_checkpoints(tmp_path, 2)
    assert sorted(p.name for p in deleted) == ["epoch_009.pt", "epoch_010.pt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best.pt", "best_whole.pt", "epoch_011.pt",
                                                          "epoch_1000.pt", "last.pt"]  # fmt: skip
    assert ckpt.prune_epoch_checkpoints(tmp_path, None) == [] and len(list(tmp_path.iterdir())) == 5


def test_a_stop_mid_epoch_leaves_best_pt_and_its_metrics(tiny_data: Path, tmp_path: Path) -> None:
    from cml.train.metrics_file import read_metrics_json

    out = tmp_path / "run"
    result = train(compose_cfg(tiny_overrides(tiny_data, out, "train.max_steps=1", "train.stages=[landmarks]",
                                              "augment=none")))  # fmt: skip
    assert result["global_step"] == 1 and result["stopped"] == 1.0  # stopped after 1 of the epoch's 2 steps
    best = ckpt.load_checkpoint(out / "checkpoints" / "best.pt")
    assert best["global_step"] == 1 and best["state"]["step_in_epoch"] == 1
    metrics = read_metrics_json(out / "metrics.json")
    assert metrics["model"] == str(out / "checkpoints" / "best.pt") and metrics["split"] == "val"
    assert metrics["ne"]["average"] == pytest.approx(result["val_ne"]) and metrics["num_samples"] == 4


def test_a_training_set_smaller_than_a_batch_fails_before_anything_is_written(tiny_data: Path, tmp_path: Path) -> None:
    from cml.errors import UserError

    out = tmp_path / "run"
    with pytest.raises(UserError, match=r"8 training sample\(s\) \(split 'train'\) but train.batch_size=16"):
        train(compose_cfg(tiny_overrides(tiny_data, out, "train.batch_size=16")))
    assert not out.exists()


def test_an_epoch_whose_batches_are_all_skipped_is_an_error(tiny_data: Path, tmp_path: Path) -> None:
    from cml.errors import UserError

    root = tmp_path / "broken"
    shutil.copytree(tiny_data, root)
    for img in (root / "images").iterdir():
        img.write_bytes(b"not a png")
    with pytest.raises(UserError, match=r"landmarks epoch 0 took no optimizer step: every batch was skipped"):
        train(compose_cfg(tiny_overrides(root, tmp_path / "run", "train.stages=[landmarks]", "augment=none")))


def test_render_if_missing_renders_a_missing_synthetic_set(tmp_path: Path) -> None:
    from cml.train.builders import read_all, render_if_missing

    root = tmp_path / "data" / "synthetic"
    cfg = compose_cfg([f"data.root={root}", "data.render.count=3", "data.render.size=[64,48]",
                       "data.render_if_missing=true", f"out_dir={tmp_path}"])  # fmt: skip
    assert render_if_missing(cfg.data) is True
    assert len(read_all(cfg.data)) == 3
    assert render_if_missing(cfg.data) is False  # present now: nothing to do


def test_extra_roots_train_on_several_rendered_sets_and_a_missing_one_is_named(tmp_path: Path) -> None:
    """``data.extra_roots`` adds more sets (each with its own splits) after ``data.root``; a missing one is named."""
    from cml.errors import MissingPathError
    from cml.train.builders import read_all, select_split

    a = write_inlab_dataset(tmp_path / "scene_a", n=6, seed=0)
    b = write_inlab_dataset(tmp_path / "scene_b", n=9, seed=1)
    data = OmegaConf.create({"format": "inlab", "root": str(a), "extra_roots": [str(b)], "left_right": "image",
                             "on_error": "raise"})  # fmt: skip
    anns = read_all(data)
    assert len(anns) == 15 and {p.image_path.parent.parent.name for p in anns} == {"scene_a", "scene_b"}
    assert len(select_split(anns, "val")) == 2 + 3  # every third sample of each set
    data.extra_roots = [str(b), str(tmp_path / "nowhere")]
    with pytest.raises(MissingPathError, match=r"nowhere does not exist \(data\.extra_roots\[1\]="):
        read_all(data)


def test_stage_time_share_ends_a_stage_at_its_share_of_the_cap_and_the_next_one_runs(
    tiny_data: Path, tmp_path: Path
) -> None:
    # The first stage's share (1 part in 10^6 of a one-hour cap, about 4 ms) is used up by its first epoch: it ends
    # there instead of training its 3 epochs, and the second stage runs its own 2 (the cap is far away).
    out = tmp_path / "run"
    cfg = compose_cfg(tiny_overrides(
        tiny_data, out, "train.stages=[landmarks,all]", "augment=none", "train.early_stopping_patience=0",
        "train.stage_epochs={landmarks: 3, all: 2}", "train.max_time_s=3600",
        "train.stage_time_share={landmarks: 1, all: 999999}",
    ))  # fmt: skip
    train(cfg)
    history = json.loads((out / "history.json").read_text())
    assert [epoch for epoch, _ in history["val_ne"]] == [1, 2, 3]  # 1 epoch of landmarks + 2 of all
    blob = torch.load(out / "checkpoints" / "last.pt", map_location="cpu", weights_only=False)
    assert blob["state"]["stage_index"] == 1


@pytest.mark.parametrize(
    ("overrides", "message"),
    [(["train.max_time_s=60", "train.stage_time_share={landmarks: 1}"], "every stage"),
     (["train.max_time_s=60", "train.stage_time_share={landmarks: 1, whole: 0}"], "stage_time_share.whole"),
     (["train.stage_time_share={landmarks: 1, whole: 1}"], "set train.max_time_s")],
)  # fmt: skip
def test_a_stage_time_share_that_cannot_work_is_named(tmp_path: Path, overrides: list[str], message: str) -> None:
    with pytest.raises(UserError, match=message):
        check_train_config(compose_cfg([*overrides, f"out_dir={tmp_path}"]))
