"""ONNX export: the checked file, its contract, parity with PyTorch, and the torch-free robot-side runner."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from torch import nn

from cml.data.codec import HeatmapCodec
from cml.data.preprocess import crop_bbox, flip_batch, merge_flip
from cml.data.tables import CATEGORY_NAMES, FLIP_INDICES, LANDMARK_NAMES
from cml.models import IMAGENET_MEAN, IMAGENET_STD, LandmarkCategoryNet, build_model
from cml.robot.perception import OnnxLandmarkDetector, softmax
from cml.train.cli import export_main
from cml.train.export import export_onnx

TOL = 1e-4


def trained_like(model: LandmarkCategoryNet, seed: int = 0) -> LandmarkCategoryNet:
    """Give a fresh network the statistics of a trained one: non-trivial BN running stats, O(1) heatmaps with clear
    peaks, an active attention branch. Parity on near-zero outputs would prove nothing."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.running_mean.copy_(torch.rand(m.running_mean.shape, generator=g) * 0.4 - 0.2)
                m.running_var.copy_(torch.rand(m.running_var.shape, generator=g) + 0.5)
        w = model.landmark_branch.to_heatmaps.weight
        w.copy_(torch.randn(w.shape, generator=g) * 0.5)
        c = model.attention.combine.weight
        c.copy_(torch.randn(c.shape, generator=g) * 0.05)
    return model.eval()


def images(batch: int, size: int, seed: int) -> torch.Tensor:
    return torch.randn(batch, 3, size, size, generator=torch.Generator().manual_seed(seed))


def assert_parity(model: LandmarkCategoryNet, detector: OnnxLandmarkDetector, batch: int, seed: int) -> None:
    size = model.input_size
    x = images(batch, size, seed)
    with torch.no_grad():
        ref = {k: v.numpy() for k, v in model(x).items()}
    got = detector.run(x.numpy())
    assert set(got) == set(ref)
    for key in ref:
        assert got[key].shape == ref[key].shape
        err = float(np.abs(got[key] - ref[key]).max())
        assert err <= TOL, f"{key}: max abs difference {err:.2e} > {TOL}"
    assert np.abs(ref["heatmaps"]).max() > 0.1  # the comparison is on outputs of a meaningful size
    codec = HeatmapCodec((size, size), (size, size))
    a, b = codec.decode(got["heatmaps"]), codec.decode(ref["heatmaps"])
    peak_a = got["heatmaps"].reshape(batch, 8, -1).argmax(-1)
    peak_b = ref["heatmaps"].reshape(batch, 8, -1).argmax(-1)
    assert np.array_equal(peak_a, peak_b)  # the same integer peaks ...
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-3)  # ... and sub-pixel landmarks
    np.testing.assert_allclose(a.confidence, b.confidence, rtol=0, atol=TOL)


@pytest.fixture(scope="module")
def small_export(tmp_path_factory: pytest.TempPathFactory) -> tuple[LandmarkCategoryNet, Path]:
    torch.manual_seed(0)
    model = trained_like(build_model("small", num_attributes=6))
    path = export_onnx(model, tmp_path_factory.mktemp("onnx") / "small.onnx", input_size=model.input_size,
                       metadata={"cml.dataset": "unit-test"})  # fmt: skip
    return model, path


def test_export_is_checked_named_and_has_a_dynamic_batch(small_export: tuple[LandmarkCategoryNet, Path]) -> None:
    _, path = small_export
    onnx.checker.check_model(str(path), full_check=True)
    proto = onnx.load(str(path))
    assert [i.name for i in proto.graph.input] == ["image"]
    assert [o.name for o in proto.graph.output] == ["heatmaps", "category_logits", "attribute_logits"]
    for value in [*proto.graph.input, *proto.graph.output]:
        assert value.type.tensor_type.shape.dim[0].dim_param == "batch"
    dims = [d.dim_value for d in proto.graph.input[0].type.tensor_type.shape.dim[1:]]
    assert dims == [3, 128, 128]


def test_metadata_holds_the_preprocessing_contract(small_export: tuple[LandmarkCategoryNet, Path]) -> None:
    model, path = small_export
    meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert meta["cml.input_size"] == "128"
    assert json.loads(meta["cml.mean"]) == list(IMAGENET_MEAN) and json.loads(meta["cml.std"]) == list(IMAGENET_STD)
    assert tuple(json.loads(meta["cml.landmark_names"])) == LANDMARK_NAMES
    assert tuple(json.loads(meta["cml.category_names"])) == CATEGORY_NAMES
    assert meta["cml.model_name"] == "small" and json.loads(meta["cml.model_config"]) == model.config
    assert meta["cml.weights"] == "inside" and meta["cml.dataset"] == "unit-test"


@pytest.mark.parametrize("batch", [1, 4])
def test_onnxruntime_matches_pytorch_small(small_export: tuple[LandmarkCategoryNet, Path], batch: int) -> None:
    model, path = small_export
    assert_parity(model, OnnxLandmarkDetector(path), batch, seed=batch)


def test_external_data_export(tmp_path: Path) -> None:
    torch.manual_seed(1)
    model = trained_like(build_model("small", input_size=64), seed=1)
    path = export_onnx(model, tmp_path / "ext.onnx", input_size=64, external_data=True)
    data = tmp_path / "ext.onnx.data"
    assert data.is_file() and data.stat().st_size > path.stat().st_size
    meta = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
    assert meta["cml.weights"] == "external:ext.onnx.data"
    assert_parity(model, OnnxLandmarkDetector(path), 2, seed=5)


def test_perception_imports_no_torch() -> None:
    code = "import cml.robot.perception, sys; assert 'torch' not in sys.modules, 'torch was imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_detect_maps_landmarks_back_to_the_original_image(small_export: tuple[LandmarkCategoryNet, Path]) -> None:
    _, path = small_export
    det = OnnxLandmarkDetector(path)
    rng = np.random.default_rng(0)
    crop = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
    base = det.detect(crop)
    # the input tensor is the training crop (the whole image enlarged 1.1 about its centre, black outside) with the
    # documented normalisation
    x, affine = det.preprocess(crop)
    enlarged, want = crop_bbox(crop, np.array([0, 0, 128, 128]), (128, 128), det.contract.bbox_enlarge)
    np.testing.assert_array_equal(affine, want)
    mean, std = np.array(IMAGENET_MEAN, np.float32), np.array(IMAGENET_STD, np.float32)
    manual = (enlarged.astype(np.float32) / 255 - mean) / std
    np.testing.assert_allclose(x, manual.transpose(2, 0, 1), rtol=0, atol=1e-5)
    np.testing.assert_allclose(base.bbox, [-6.4, -6.4, 134.4, 134.4], atol=1e-4)
    # the same crop inside a bigger (black) camera image, found through a bbox: shifted by the offset
    canvas = np.zeros((300, 400, 3), np.uint8)
    canvas[50:178, 70:198] = crop
    shifted = det.detect(canvas, bbox=np.array([70, 50, 198, 178]))
    np.testing.assert_allclose(shifted.landmarks, base.landmarks + np.array([70, 50]), rtol=0, atol=1e-3)
    np.testing.assert_allclose(shifted.covariance, base.covariance, rtol=1e-4, atol=1e-4)
    # probabilities and names come from the outputs and the metadata
    assert base.category_probs.shape == (50,) and abs(base.category_probs.sum() - 1) < 1e-5
    assert base.category_name == CATEGORY_NAMES[base.category] and base.landmark_names == LANDMARK_NAMES
    assert base.attribute_probs is not None and base.attribute_probs.shape == (6,)
    evals = np.linalg.eigvalsh(base.covariance.astype(np.float64))[:, -1]
    np.testing.assert_allclose(base.uncertainty, evals, rtol=1e-5)


def test_detect_rejects_bad_input(small_export: tuple[LandmarkCategoryNet, Path], tmp_path: Path) -> None:
    _, path = small_export
    det = OnnxLandmarkDetector(path)
    with pytest.raises(ValueError, match="uint8"):
        det.detect(np.zeros((128, 128, 3), np.float32))
    with pytest.raises(ValueError, match="empty inside"):
        det.detect(np.zeros((100, 100, 3), np.uint8), bbox=np.array([120, 0, 150, 50]))
    with pytest.raises(ValueError, match=r"\(B, 3, 128, 128\)"):
        det.run(np.zeros((1, 3, 64, 64), np.float32))
    proto = onnx.load(str(path))
    del proto.metadata_props[:]
    bare = tmp_path / "bare.onnx"
    onnx.save_model(proto, str(bare))
    with pytest.raises(ValueError, match="not a cml export"):
        OnnxLandmarkDetector(bare)


def test_cml_export_from_a_checkpoint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    torch.manual_seed(2)
    model = trained_like(build_model("small", num_categories=7, input_size=64), seed=2)
    ckpt = tmp_path / "last.pt"
    cfg = {"model": {"_target_": "cml.models.build_model", "name": "small", "num_categories": 7, "input_size": 64}}
    torch.save({"model": {f"module.{k}": v for k, v in model.state_dict().items()}, "config": cfg}, ckpt)
    out = tmp_path / "from_ckpt.onnx"
    assert export_main(["--checkpoint", str(ckpt), "--out", str(out)]) == 0
    assert "weights from" in capsys.readouterr().out
    det = OnnxLandmarkDetector(out)
    assert det.metadata["cml.weights_source"] == "checkpoint:last.pt" and len(det.category_names) == 7
    assert_parity(model, det, 2, seed=9)
    # without a checkpoint: fresh weights, and it says so
    fresh = tmp_path / "fresh.onnx"
    assert export_main(["--untrained", "--model", "small", "--input-size", "64", "--out", str(fresh)]) == 0
    assert "FRESHLY INITIALISED" in capsys.readouterr().out
    assert "freshly initialised" in OnnxLandmarkDetector(fresh).metadata["cml.weights_source"]
    capsys.readouterr()
    assert export_main(["--checkpoint", str(tmp_path / "missing.pt"), "--out", str(fresh)]) == 2
    assert capsys.readouterr().err == f"cml-export: error: {tmp_path / 'missing.pt'}: checkpoint file not found\n"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cml_vgg16_orn", "liu_lu_vgg16"])
def test_onnxruntime_matches_pytorch_paper_size(name: str, tmp_path: Path) -> None:
    torch.manual_seed(3)
    model = trained_like(build_model(name, num_attributes=1000), seed=3)
    path = export_onnx(model, tmp_path / f"{name}.onnx", input_size=224)
    det = OnnxLandmarkDetector(path)
    for batch in (1, 4):
        assert_parity(model, det, batch, seed=10 + batch)


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc (a folder no one can create files in)")
def test_an_unwritable_place_is_a_user_error_naming_it() -> None:
    from cml.errors import UserError

    model = build_model("small", input_size=64, width_mult=0.125).eval()
    with pytest.raises(UserError, match=r"^/proc/cml_test\.onnx: cannot write the ONNX model \("):
        export_onnx(model, "/proc/cml_test.onnx", input_size=64)


def test_flip_merge_undoes_the_mirror() -> None:
    """A network that is exactly mirror-equivariant gives the same maps on a crop and on its mirror image once they
    are flipped back with the left/right landmarks swapped: the flip test then changes nothing, and the merged
    spatial-softmax maps are logits of the mean of the two distributions."""
    rng = np.random.default_rng(0)
    a = {"heatmaps": rng.normal(size=(2, 8, 16, 16)).astype(np.float32) * 4, "category_logits": rng.normal(size=(2, 5))}
    mirrored = {"heatmaps": a["heatmaps"][:, list(FLIP_INDICES), :, ::-1], "category_logits": a["category_logits"]}
    for output in ("gaussian", "spatial_softmax"):
        merged = merge_flip(a, mirrored, output)
        codec = HeatmapCodec((16, 16), (16, 16), 1.0, heatmap_output=output)
        np.testing.assert_allclose(codec.decode(merged["heatmaps"]).positions, codec.decode(a["heatmaps"]).positions,
                                   atol=1e-4)  # fmt: skip
        np.testing.assert_allclose(merged["category_logits"], a["category_logits"], atol=1e-6)
    # two different maps: the merge is the mean of the two softmax distributions (in logit form)
    b = {"heatmaps": rng.normal(size=(2, 8, 16, 16)).astype(np.float32), "category_logits": a["category_logits"]}
    merged = merge_flip(a, b, "spatial_softmax")["heatmaps"].reshape(2, 8, -1)
    back = b["heatmaps"][:, list(FLIP_INDICES), :, ::-1].reshape(2, 8, -1)
    ea, eb = np.exp(a["heatmaps"].reshape(2, 8, -1)), np.exp(back)
    expected = 0.5 * (ea / ea.sum(-1, keepdims=True) + eb / eb.sum(-1, keepdims=True))
    np.testing.assert_allclose(np.exp(merged), expected, rtol=1e-4)
    assert flip_batch(np.arange(6).reshape(1, 1, 1, 6))[0, 0, 0].tolist() == [5, 4, 3, 2, 1, 0]


def test_cml_export_records_the_checkpoints_flip_test(tmp_path: Path) -> None:
    """``cml-export`` writes the checkpoint's ``config.flip_test`` into the model (absent: off, as for checkpoints
    made before the key), ``--no-flip-test`` overrides it, and the runner follows the metadata."""
    model = trained_like(build_model("small", num_categories=7, input_size=64), seed=3)
    cfg = {"model": {"_target_": "cml.models.build_model", "name": "small", "num_categories": 7, "input_size": 64}}
    old, new = tmp_path / "old.pt", tmp_path / "new.pt"
    torch.save({"model": model.state_dict(), "config": cfg}, old)
    torch.save({"model": model.state_dict(), "config": {**cfg, "flip_test": True}}, new)
    for ckpt, extra, expected in ((old, [], False), (new, [], True), (new, ["--no-flip-test"], False)):
        out = tmp_path / f"{ckpt.stem}{len(extra)}.onnx"
        assert export_main(["--checkpoint", str(ckpt), "--out", str(out), *extra]) == 0
        det = OnnxLandmarkDetector(out)
        assert det.metadata["cml.flip_test"] == str(expected).lower() and det.flip_test is expected
    # the runner's two passes: a detection equals the merge of the crop's and its mirror's raw outputs
    det = OnnxLandmarkDetector(tmp_path / "new0.onnx")
    image = np.random.default_rng(1).integers(0, 255, (80, 100, 3), np.uint8)
    x, _ = det.preprocess(image, np.array([10.0, 5.0, 90.0, 75.0]))
    merged = merge_flip(det.run(x[None]), det.run(flip_batch(x[None])), det.contract.heatmap_output)
    one_pass = OnnxLandmarkDetector(tmp_path / "new0.onnx", flip_test=False).detect(image, [10, 5, 90, 75])
    both = det.detect(image, [10, 5, 90, 75])
    np.testing.assert_allclose(both.category_probs, softmax(merged["category_logits"][0]), rtol=1e-5, atol=1e-7)
    assert not np.allclose(both.category_probs, one_pass.category_probs)
