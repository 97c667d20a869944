"""Config values that cannot work fail at once with a UserError naming the key; defaults do not depend on the cwd."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from omegaconf import DictConfig

from cml.errors import MissingPathError, UserError
from cml.train.config_checks import check_eval_config, check_train_config


def compose_cfg(name: str, overrides: list[str]) -> DictConfig:
    with initialize_config_module(config_module="cml.configs", version_base="1.3"):
        return compose(config_name=name, overrides=overrides)


def test_the_shipped_train_and_eval_configs_pass(tmp_path: Path) -> None:
    check_train_config(compose_cfg("train", [f"out_dir={tmp_path}"]))
    check_train_config(compose_cfg("train", ["experiment=demo", f"out_dir={tmp_path}"]))
    (tmp_path / "m.onnx").write_bytes(b"checked later, by onnxruntime")
    check_eval_config(compose_cfg("eval", [f"onnx={tmp_path / 'm.onnx'}"]))


@pytest.mark.parametrize(
    ("override", "says"),
    [
        ("train.max_steps=abc", "train.max_steps must be a whole number >= 1 or null, got 'abc'"),
        ("train.max_steps=0", "train.max_steps must be a whole number >= 1 or null, got 0"),
        ("train.batch_size=0", "train.batch_size must be a whole number >= 1, got 0"),
        ("train.batch_size=2.5", "train.batch_size must be a whole number >= 1, got 2.5"),
        ("train.max_epochs=true", "train.max_epochs must be a whole number >= 1, got True"),
        ("train.max_time_s=-1", "train.max_time_s must be a number > 0 or null, got -1"),
        ("train.keep_epochs=-2", "train.keep_epochs must be a whole number >= 0 or null, got -2"),
        ("train.grad_clip_norm=nan", "train.grad_clip_norm must be a number > 0 or null, got nan"),
        ("train.stages=[landmark]", "train.stages must be a non-empty list of ['landmarks', 'whole', 'all']"),
        ("train.stage_epochs={landmark: 2}", "train.stage_epochs: unknown stage 'landmark'"),
        ("train.stage_epochs={whole: x}", "train.stage_epochs.whole must be a whole number >= 0, got 'x'"),
        ("data.on_error=ignore", "data.on_error must be one of 'skip', 'raise', got 'ignore'"),
        ("device=gpu", "device must be auto, cpu, cuda or cuda:N, got 'gpu'"),
    ],
)
def test_a_bad_training_value_names_its_key(override: str, says: str) -> None:
    with pytest.raises(UserError) as err:
        check_train_config(compose_cfg("train", [override, "out_dir=/tmp/unused"]))
    assert str(err.value).startswith(says)


def test_resume_from_a_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(MissingPathError, match=r"resume=.*nowhere\.pt: no such file"):
        check_train_config(compose_cfg("train", [f"resume={tmp_path / 'nowhere.pt'}", f"out_dir={tmp_path}"]))


@pytest.mark.parametrize(
    ("overrides", "says"),
    [
        ([], "give exactly one of checkpoint=PATH"),
        (["checkpoint=a.pt", "onnx=b.onnx"], "give exactly one of checkpoint=PATH"),
        (["checkpoint=model.onnx"], "checkpoint=model.onnx is an ONNX model; evaluate it with onnx=model.onnx"),
        (["checkpoint=/nowhere/best.pt"], "checkpoint=/nowhere/best.pt: no such file"),
        (["onnx=/nowhere/m.onnx"], "onnx=/nowhere/m.onnx: no such file"),
    ],
)
def test_a_bad_evaluation_request_is_named(overrides: list[str], says: str) -> None:
    with pytest.raises(UserError) as err:
        check_eval_config(compose_cfg("eval", overrides))
    assert str(err.value).startswith(says)


def test_shared_data_is_the_same_from_any_working_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("CML_SHARED_DATA", raising=False)
    here = compose_cfg("eval", ["data=inlab"]).data.root
    monkeypatch.chdir(tmp_path)
    assert compose_cfg("eval", ["data=inlab"]).data.root == here
    assert Path(here).is_absolute() and here.endswith("shared/datasets/inlab-dev")
    monkeypatch.setenv("CML_SHARED_DATA", str(tmp_path / "mine"))
    assert compose_cfg("eval", ["data=inlab"]).data.root == str(tmp_path / "mine" / "inlab-dev")
