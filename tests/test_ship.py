"""The model card says which weights its k-fold rows started from."""

from __future__ import annotations

from pathlib import Path

import torch

from cml.train.checkpoint import weights_fingerprint
from cml.train.ship import kfold_intro


def _net(seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    return torch.nn.Sequential(torch.nn.Linear(4, 3), torch.nn.BatchNorm1d(3))


def test_weights_fingerprint_follows_the_weights_not_the_object() -> None:
    a, b = _net(0), _net(0)
    assert weights_fingerprint(a) == weights_fingerprint(b)
    assert weights_fingerprint(a) != weights_fingerprint(_net(1))
    # the fp16 file and the fp32 checkpoint it was rounded from compute differently, so they must not match
    rounded = _net(0)
    rounded.load_state_dict({k: v.half().float() if v.is_floating_point() else v for k, v in a.state_dict().items()})
    assert weights_fingerprint(rounded) != weights_fingerprint(a)


def test_kfold_intro_names_whether_the_kfold_started_from_this_file() -> None:
    kfold = {"k": 5, "seed": 0, "init_checkpoint": "runs/x/best.pt", "init_weights_sha256": "ab" * 32}
    assert "from this file's weights" in kfold_intro(kfold, "ab" * 32)
    other = kfold_intro(kfold, "cd" * 32)
    assert "from other weights than this file's" in other and "runs/x/best.pt" in other
    assert "did not record" in kfold_intro({k: v for k, v in kfold.items() if k != "init_weights_sha256"}, "ab" * 32)


def test_a_second_ship_of_the_same_run_keeps_the_init_provenance_the_first_recorded(tmp_path) -> None:
    from cml.train.checkpoint import save_checkpoint
    from cml.train.ship import _previous_init

    init = {"path": "cml/models/weights/cml_small_synthetic.pt", "sha256": "ef" * 32, "commit": "3ee7338"}
    out = save_checkpoint(tmp_path / "shipped.pt", {"model": {}, "shipped": {"run": "/runs/a", "checkpoint": "best.pt",
                                                                            "init": init}})  # fmt: skip
    assert _previous_init(out, Path("/runs/a"), "best.pt") == init
    assert _previous_init(out, Path("/runs/b"), "best.pt") is None  # another run: hash its init_checkpoint afresh
    assert _previous_init(tmp_path / "missing.pt", Path("/runs/a"), "best.pt") is None


def test_rounding_counts_the_landmarks_fp16_moved(tmp_path) -> None:
    import numpy as np

    from cml.train.ship import _rounding

    ref = np.zeros((3, 8, 2), np.float32)
    shipped = ref.copy()
    shipped[1, 0] = (30.0, 40.0)  # one landmark jumped 50 px (a two-peaked heatmap decoded at its other peak)
    shipped[2, 5] = (0.5, 0.0)  # sub-pixel noise does not count
    for name, lms in (("a", shipped), ("b", ref)):
        (tmp_path / name).mkdir()
        np.savez(tmp_path / name / "predictions.npz", landmarks=lms)
    r = _rounding(tmp_path / "a", tmp_path / "b", {"ne": {"average": 0.1}})
    assert r == {"reference_ne": 0.1, "max_shift_px": 50.0, "moved_over_1px": 1, "landmarks": 24}


def test_a_fine_tuning_run_records_the_file_it_started_from(tmp_path: Path) -> None:
    import hashlib
    import json

    from hydra import compose, initialize_config_module

    from cml.train.ship import _init_line, _init_provenance
    from cml.train.train import train
    from tests.fixtures import write_inlab_dataset

    root = write_inlab_dataset(tmp_path / "data", n=8, size=96)
    tiny = ["model.input_size=64", "+model.width_mult=0.125", "train.batch_size=4", "train.num_workers=0",
            "train.val_images=2", "train.max_epochs=1", "train.stage_epochs=null", "train.stages=[landmarks]",
            f"data.root={root}", "data.train_split=train", "data.val_split=val"]  # fmt: skip
    start = tmp_path / "start" / "checkpoints" / "best.pt"
    with initialize_config_module(config_module="cml.configs", version_base="1.3"):
        train(compose("train", overrides=[f"out_dir={tmp_path / 'start'}", *tiny]))
        tuned = compose("train", overrides=[f"out_dir={tmp_path / 'tuned'}", f"init_checkpoint={start}", *tiny])
    sha = hashlib.sha256(start.read_bytes()).hexdigest()
    train(tuned)
    record = json.loads((tmp_path / "tuned" / "init.json").read_text())
    assert record["path"] == str(start) and record["sha256"] == sha and len(record["weights_sha256"]) == 64
    # a run fine-tuned from `tuned` (not in any repository): the card follows the chain back to scratch
    chain = _init_provenance({"init_checkpoint": str(tmp_path / "tuned" / "checkpoints" / "best.pt")})
    assert chain is not None and chain["made_by"]["run"] == str(tmp_path / "tuned")
    assert chain["made_by"]["init"]["path"] == str(start) and chain["made_by"]["init"]["made_by"]["init"] is None
    line = _init_line(chain)[0]
    assert f"of run `{tmp_path / 'tuned'}`" in line
    assert line.endswith("which started from scratch (no pretrained weights).")
    start.write_bytes(b"overwritten since")  # e.g. the shipped file, replaced by this very run
    assert _init_provenance({"init_checkpoint": str(start)}, tmp_path / "tuned")["sha256"] == sha


def test_a_restored_earlier_shipped_file_is_named_by_its_commit(tmp_path: Path) -> None:
    """``git show <commit>:<weights> > before.pt`` (how a shipped run is redone) names that commit, not "not in the
    repository"."""
    import hashlib
    import json
    import subprocess

    from cml.train.ship import NOT_IN_REPOSITORY, _init_provenance

    repo = tmp_path / "repo"
    (repo / "weights").mkdir(parents=True)
    shipped = repo / "weights" / "model.pt"
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    shipped.write_bytes(b"first model")
    subprocess.run([*git, "add", "weights/model.pt"], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "first"], check=True)
    first = subprocess.run([*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    shipped.write_bytes(b"second model")
    subprocess.run([*git, "commit", "-q", "-am", "second"], check=True)
    restored = tmp_path / "before.pt"
    restored.write_bytes(b"first model")
    run = tmp_path / "run"
    run.mkdir()
    sha = hashlib.sha256(b"first model").hexdigest()
    (run / "init.json").write_text(json.dumps({"path": str(restored), "sha256": sha}))
    cfg = {"init_checkpoint": str(restored)}
    assert _init_provenance(cfg, run)["commit"] == NOT_IN_REPOSITORY
    assert _init_provenance(cfg, run, shipped=shipped) == {"path": str(restored), "sha256": sha, "commit": first}
