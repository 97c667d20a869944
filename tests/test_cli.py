"""The console scripts as a user meets them (issue 14): each runs in a subprocess on a tiny cml-synth set.

A user's mistake ends in one line ``<prog>: error: <message>`` on stderr, no traceback, exit status 2; a failed job
never exits 0; a run that cannot train fails before its first epoch and leaves no folder behind.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

VENV_BIN = Path(sys.executable).parent
#: cml-train on the tiny set: 10 training samples, 1 validation, 1 test; 2 steps per epoch of batch 4.
TINY = ["model.input_size=64", "+model.width_mult=0.125", "train.batch_size=4", "train.num_workers=0",
        "train.val_images=2", "train.stages=[landmarks]", "train.max_steps=2", "augment=none"]  # fmt: skip


def run(cmd: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess[str]:
    cwd.mkdir(parents=True, exist_ok=True)
    full = {**os.environ, "OMP_NUM_THREADS": "1", "CML_NO_PROGRESS": "1", "PYTHONUNBUFFERED": "1", **env}
    tool = str(VENV_BIN / cmd[0])
    return subprocess.run([tool, *cmd[1:]], cwd=cwd, env=full, capture_output=True, text=True, timeout=300)


def assert_user_error(p: subprocess.CompletedProcess[str], prog: str, *says: str) -> str:
    """Exit status 2, one ``prog: error:`` line opening stderr, no traceback, and every snippet in the message."""
    assert p.returncode == 2, (p.returncode, p.stderr[-3000:])
    assert "Traceback" not in p.stderr, p.stderr[-3000:]
    err = p.stderr[p.stderr.index(f"{prog}: error: ") :]
    assert err.count(f"{prog}: error:") == 1 and f"error: {prog}:" not in err, err
    for snippet in says:
        assert snippet in err, (snippet, err)
    return err


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("synth") / "synth"
    p = run(["cml-synth", str(root), "--count", "12", "--size", "128", "96"], root.parent)
    assert p.returncode == 0, p.stderr[-2000:]
    return root


@pytest.fixture(scope="module")
def trained(synth: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """A 2-step run in ``<tmp>/runs/tiny``, started from ``<tmp>/cwd``."""
    base = tmp_path_factory.mktemp("trained")
    out = base / "runs" / "tiny"
    p = run(["cml-train", *TINY, f"data.root={synth}", f"out_dir={out}"], base / "cwd")
    assert p.returncode == 0, p.stderr[-3000:]
    return out, p


def test_cml_train_says_what_it_trained_and_keeps_hydra_files_in_the_run_folder(
    trained: tuple[Path, subprocess.CompletedProcess[str]],
) -> None:
    out, p = trained
    assert "trained 2 optimizer steps x batch 4 = 8 samples (10 training samples" in p.stdout
    assert f"-> {out / 'checkpoints' / 'best.pt'}" in p.stdout
    assert "best validation (val split, 1 samples): NE" in p.stdout
    assert "stopped by max_steps" in p.stdout
    assert (out / "metrics.json").is_file() and (out / ".hydra" / "overrides.yaml").is_file()
    assert list((out.parent.parent / "cwd").iterdir()) == []  # no outputs/train/<time>/ beside it


def test_a_run_that_cannot_take_a_step_fails_before_the_first_epoch(synth: Path, tmp_path: Path) -> None:
    p = run(["cml-train", *TINY, f"data.root={synth}", f"out_dir={tmp_path / 'run'}", "train.batch_size=32"],
            tmp_path / "cwd")  # fmt: skip
    assert_user_error(p, "cml-train", "10 training sample(s) (split 'train') but train.batch_size=32",
                      "no epoch would take an optimizer step", "train.batch_size=10 or lower")  # fmt: skip
    assert not (tmp_path / "run").exists() and list((tmp_path / "cwd").iterdir()) == []


@pytest.mark.parametrize(
    ("override", "says"),
    [
        ("train.max_steps=abc", "train.max_steps must be a whole number >= 1 or null, got 'abc'"),
        ("data.on_error=ignore", "data.on_error must be one of 'skip', 'raise', got 'ignore'"),
    ],
)
def test_a_bad_config_value_fails_at_once_naming_its_key(synth: Path, tmp_path: Path, override: str, says: str) -> None:
    p = run(["cml-train", *TINY, f"data.root={synth}", f"out_dir={tmp_path / 'run'}", override], tmp_path)
    assert_user_error(p, "cml-train", says)
    assert not (tmp_path / "run").exists()


def test_cml_train_in_a_fresh_folder_says_how_to_render_the_data(tmp_path: Path) -> None:
    p = run(["cml-train"], tmp_path)
    assert_user_error(p, "cml-train", f"dataset root {tmp_path / 'data' / 'synthetic'} does not exist",
                      "`cml-synth data/synthetic --count 480", "data.render_if_missing=true")  # fmt: skip
    assert list(tmp_path.iterdir()) == []  # no empty outputs/train/<time>/ left behind


def test_a_df_experiment_without_deepfashion_is_one_clean_error(tmp_path: Path) -> None:
    p = run(["cml-train", "experiment=df_rotation_elastic", f"paths.shared_data={tmp_path / 'none'}"], tmp_path)
    assert_user_error(p, "cml-train", "DeepFashion is not shipped with cml", "data.root=/path/to/it")


@pytest.mark.parametrize("prog", ["cml-eval", "cml-export"])
@pytest.mark.parametrize("kind", ["truncated", "empty", "onnx"])
def test_an_unreadable_checkpoint_is_named_not_a_traceback(
    trained: tuple[Path, subprocess.CompletedProcess[str]], tmp_path: Path, prog: str, kind: str
) -> None:
    good = (trained[0] / "checkpoints" / "best.pt").read_bytes()
    bad = tmp_path / ("model.onnx" if kind == "onnx" else f"{kind}.pt")
    bad.write_bytes({"truncated": good[: len(good) // 2], "empty": b"", "onnx": good}[kind])
    if prog == "cml-eval":
        p = run(["cml-eval", f"checkpoint={bad}", "data=synthetic", f"data.root={tmp_path}"], tmp_path)
    else:
        p = run(["cml-export", "--checkpoint", str(bad), "--out", str(tmp_path / "out.onnx")], tmp_path)
    says = {"truncated": "not a readable checkpoint", "empty": "the file is empty", "onnx": "is an ONNX model"}[kind]
    assert_user_error(p, prog, str(bad), says)


def test_a_random_bytes_onnx_is_named_not_a_traceback(synth: Path, tmp_path: Path) -> None:
    bad = tmp_path / "random.onnx"
    bad.write_bytes(os.urandom(2048))
    p = run(["cml-eval", f"onnx={bad}", "data=synthetic", f"data.root={synth}"], tmp_path)
    assert_user_error(p, "cml-eval", str(bad))


@pytest.mark.parametrize("where", ["a folder", "under a file", "a missing parent"])
def test_cml_export_says_where_it_cannot_write_and_creates_a_missing_parent(
    trained: tuple[Path, subprocess.CompletedProcess[str]], tmp_path: Path, where: str
) -> None:
    (tmp_path / "a_file").write_text("x")
    out = {"a folder": tmp_path, "under a file": tmp_path / "a_file" / "m.onnx",
           "a missing parent": tmp_path / "new" / "dir" / "m.onnx"}[where]  # fmt: skip
    p = run(["cml-export", "--checkpoint", str(trained[0] / "checkpoints" / "best.pt"), "--out", str(out)], tmp_path)
    if where == "a folder":
        assert_user_error(p, "cml-export", f"{tmp_path} is a folder; give the ONNX file to write")
    elif where == "under a file":
        assert_user_error(p, "cml-export", "cannot create its folder", "a_file")
    else:
        assert p.returncode == 0 and out.stat().st_size > 0, p.stderr[-2000:]


def test_cml_eval_help_and_a_typo_in_an_override(tmp_path: Path) -> None:
    p = run(["cml-eval", "--help"], tmp_path)
    assert p.returncode == 0 and p.stdout.startswith("usage: cml-eval checkpoint=PATH | onnx=PATH"), p.stderr
    assert "synthetic" in p.stdout.splitlines()[0] and "--compare" in p.stdout
    p = run(["cml-eval", "chekpoint=x.pt"], tmp_path)
    err = assert_user_error(p, "cml-eval", "Could not override 'chekpoint'", "cml-eval --help")
    assert len(err.splitlines()) <= 4


def test_cml_eval_without_a_model_says_so_once(synth: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CML_SHIPPED_MODEL", str(tmp_path / "no_shipped_model.pt"))  # no default model to fall back on
    p = run(["cml-eval", "data=synthetic", f"data.root={synth}"], tmp_path)
    err = assert_user_error(p, "cml-eval", "give exactly one of checkpoint=PATH")
    assert err.count("\n") == 1 and err.startswith("cml-eval: error: give exactly one")  # said once, on one line


def test_evaluations_of_different_sets_get_their_own_folders(
    trained: tuple[Path, subprocess.CompletedProcess[str]], synth: Path, tmp_path: Path
) -> None:
    ckpt = trained[0] / "checkpoints" / "best.pt"
    lab = tmp_path / "lab"
    shutil.copytree(synth, lab)
    a = run(["cml-eval", f"checkpoint={ckpt}", "data=synthetic", f"data.root={synth}"], tmp_path)
    b = run(["cml-eval", f"checkpoint={ckpt}", "data=inlab", f"data.root={lab}", "data.left_right=image"], tmp_path)
    assert a.returncode == b.returncode == 0, (a.stderr[-2000:], b.stderr[-2000:])
    found = sorted(str(p.parent.relative_to(tmp_path)) for p in (tmp_path / "outputs").rglob("metrics.json"))
    assert found == ["outputs/eval/lab-val/tiny-best", "outputs/eval/synth-test/tiny-best"]
    # two evaluations on the same samples compare sample by sample; on different samples they are refused
    synth_eval, lab_eval = tmp_path / "outputs/eval/synth-test/tiny-best", tmp_path / "outputs/eval/lab-val/tiny-best"
    p = run(["cml-eval", "--paired", str(synth_eval), str(synth_eval), "--names", "a", "b"], tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "| +0.0000 | [+0.0000, +0.0000] |" in p.stdout
    p = run(["cml-eval", "--paired", str(synth_eval), str(lab_eval)], tmp_path)
    assert_user_error(p, "cml-eval", "not evaluated on the same samples")
    p = run(["cml-eval", "--paired", str(synth_eval), str(tmp_path / "empty")], tmp_path)
    assert_user_error(p, "cml-eval", "no predictions file")


def test_compare_reads_training_folders_and_says_what_writes_a_missing_metrics_file(
    trained: tuple[Path, subprocess.CompletedProcess[str]], tmp_path: Path
) -> None:
    out, _ = trained
    again = tmp_path / "again"
    shutil.copytree(out, again)
    p = run(["cml-eval", "--compare", str(out), str(again), "--names", "first", "again"], tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "### Normalized error — synth" in p.stdout
    assert "\n| first | " in p.stdout and "\n| again | " in p.stdout
    p = run(["cml-eval", "--compare", str(out), str(tmp_path / "empty")], tmp_path)
    assert_user_error(p, "cml-eval", f"{tmp_path / 'empty' / 'metrics.json'}: no metrics file", "cml-train writes one")


def test_missing_shared_data_names_the_variable_and_the_key(
    trained: tuple[Path, subprocess.CompletedProcess[str]], tmp_path: Path
) -> None:
    ckpt = trained[0] / "checkpoints" / "best.pt"
    p = run(["cml-eval", f"checkpoint={ckpt}", "data=inlab"], tmp_path, CML_SHARED_DATA=str(tmp_path / "nowhere"))
    assert_user_error(p, "cml-eval", f"{tmp_path / 'nowhere' / 'inlab-dev'} does not exist", "CML_SHARED_DATA",
                      "paths.shared_data")  # fmt: skip


def test_cml_eval_fails_when_most_samples_are_unreadable_and_says_which(
    trained: tuple[Path, subprocess.CompletedProcess[str]], synth: Path, tmp_path: Path
) -> None:
    root = tmp_path / "broken"
    shutil.copytree(synth, root)
    images = sorted((root / "images").iterdir())
    for img in images[1:]:
        img.write_bytes(b"not an image")
    p = run(["cml-eval", f"checkpoint={trained[0] / 'checkpoints' / 'best.pt'}", "data=synthetic",
             f"data.root={root}", "split=null", f"out_dir={tmp_path / 'ev'}"], tmp_path)  # fmt: skip
    assert_user_error(p, "cml-eval", "only 1 of 12 samples", "more than max_skipped=0.05", images[1].name)
    assert "evaluated 1 of 12 samples" in p.stdout and (tmp_path / "ev" / "metrics.json").is_file()


def test_cml_eval_without_images_lists_what_is_missing(
    trained: tuple[Path, subprocess.CompletedProcess[str]], synth: Path, tmp_path: Path
) -> None:
    root = tmp_path / "no_images"
    shutil.copytree(synth, root)
    shutil.rmtree(root / "images")
    p = run(["cml-eval", f"checkpoint={trained[0] / 'checkpoints' / 'best.pt'}", "data=synthetic",
             f"data.root={root}"], tmp_path)  # fmt: skip
    assert_user_error(p, "cml-eval", "no usable samples in split 'test'", "12 bad sample(s)", "not found")


def test_cml_eval_reports_the_same_repairs_as_cml_data_check(
    trained: tuple[Path, subprocess.CompletedProcess[str]], synth: Path, tmp_path: Path
) -> None:
    """One data path: a bbox a pixel past the image edge is clipped, and evaluation says so as the check does."""
    import csv

    import cv2

    root = tmp_path / "edge"
    shutil.copytree(synth, root)
    with (root / "info.csv").open(newline="") as f:
        rows = list(csv.reader(f))
    header, first = rows[0], rows[1]
    width = cv2.imread(str(root / "images" / first[header.index("image_name")])).shape[1]
    first[header.index("x_2")] = str(width + 1)  # one pixel past the right edge
    first[header.index("evaluation_status")] = "test"
    with (root / "info.csv").open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    check = run(["cml-data", "check", str(root)], tmp_path)
    assert check.returncode == 0 and "repaired x1: bbox past the image edge clipped" in check.stdout, check.stdout
    p = run(["cml-eval", f"checkpoint={trained[0] / 'checkpoints' / 'best.pt'}", "data=synthetic",
             f"data.root={root}", f"out_dir={tmp_path / 'ev'}"], tmp_path)  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    assert "repaired x1: bbox past the image edge clipped" in p.stdout, p.stdout
    report = json.loads((tmp_path / "ev" / "metrics.json").read_text())["extra"]["data_report"]
    assert report["repairs"] == {"bbox past the image edge clipped": 1}
