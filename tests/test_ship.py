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
