"""The onnxruntime runner (cml.robot.perception): every bad file, bad contract and bad input gives a clear error
that names the file or the argument; bboxes partly outside the image are clipped, wholly outside refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from cml.data.preprocess import DEFAULT_BBOX_ENLARGE, crop_bbox
from cml.models import build_model
from cml.robot.perception import REQUIRED_KEYS, OnnxLandmarkDetector
from cml.train.export import export_onnx

SIZE = 64


@pytest.fixture(scope="module")
def model_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny exported model (the CPU-size network at 64 x 64, random weights)."""
    torch.manual_seed(0)
    model = build_model("small", input_size=SIZE).eval()
    return export_onnx(model, tmp_path_factory.mktemp("onnx") / "tiny.onnx", input_size=SIZE)


@pytest.fixture(scope="module")
def detector(model_path: Path) -> OnnxLandmarkDetector:
    return OnnxLandmarkDetector(model_path)


def with_metadata(src: Path, dst: Path, **changes: str | None) -> Path:
    """A copy of ``src`` whose ``metadata_props`` have ``changes`` applied (``None`` deletes the key)."""
    proto = onnx.load(str(src))
    meta = {p.key: p.value for p in proto.metadata_props}
    for key, value in changes.items():
        key = key.replace("__", ".")
        if value is None:
            meta.pop(key)
        else:
            meta[key] = value
    del proto.metadata_props[:]
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save_model(proto, str(dst))
    return dst


# ---------------------------------------------------------------------------------------------------- files
def test_unreadable_files_are_named_with_the_reason(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"nope\.onnx: ONNX model not found"):
        OnnxLandmarkDetector(tmp_path / "nope.onnx")
    (tmp_path / "models").mkdir()
    with pytest.raises(ValueError, match=r"models: ONNX model not found \(no such file\)"):
        OnnxLandmarkDetector(tmp_path / "models")  # a folder
    (tmp_path / "empty.onnx").write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.onnx: ONNX model file is empty \(0 bytes\)"):
        OnnxLandmarkDetector(tmp_path / "empty.onnx")
    (tmp_path / "noise.onnx").write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    with pytest.raises(ValueError, match=r"noise\.onnx: onnxruntime cannot load it as an ONNX model"):
        OnnxLandmarkDetector(tmp_path / "noise.onnx")


def test_a_missing_external_data_file_is_named(tmp_path: Path) -> None:
    torch.manual_seed(1)
    path = export_onnx(build_model("small", input_size=SIZE).eval(), tmp_path / "ext.onnx", input_size=SIZE,
                       external_data=True)  # fmt: skip
    assert OnnxLandmarkDetector(path).input_size == SIZE
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(path, alone / "ext.onnx")  # without ext.onnx.data beside it
    with pytest.raises(ValueError, match=r"ext\.onnx: onnxruntime cannot load it.*ext\.onnx\.data"):
        OnnxLandmarkDetector(alone / "ext.onnx")


# ------------------------------------------------------------------------------------------------- metadata
@pytest.mark.parametrize("key", REQUIRED_KEYS)
def test_each_missing_contract_key_is_named(model_path: Path, tmp_path: Path, key: str) -> None:
    bad = with_metadata(model_path, tmp_path / "bad.onnx", **{key.replace(".", "__"): None})
    with pytest.raises(ValueError, match=rf"bad\.onnx: not a cml export, metadata lacks \['{key}'\]"):
        OnnxLandmarkDetector(bad)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"cml__input_size": "sixty-four"}, r"metadata cml\.input_size='sixty-four' is not valid JSON"),
        ({"cml__input_size": "[64]"}, r"metadata cml\.input_size='\[64\]' must be a JSON int"),
        ({"cml__input_size": "0"}, r"cml\.input_size=0 must be positive"),
        ({"cml__mean": "[0.5, 0.5]"}, r"metadata cml\.mean='\[0\.5, 0\.5\]' must be 3 numbers \(R, G, B\)"),
        ({"cml__std": "[0.2, 0.0, 0.2]"}, r"metadata cml\.std=\[0\.2.*\] must be positive"),
        ({"cml__landmark_names": "left_collar"}, r"cml\.landmark_names='left_collar' is not valid JSON"),
        ({"cml__input_size": "96"}, r"input 'image' has shape \['batch', 3, 64, 64\], metadata cml\.input_size=96"),
        ({"cml__outputs": '["heatmaps", "logits"]'}, r"outputs \['logits'\] named by metadata cml\.outputs"),
        ({"cml__landmark_names": json.dumps(["a"] * 7)}, r"'heatmaps' has 8 channels, metadata cml\.landmark_names"),
        ({"cml__category_names": '["Tee"]'}, r"'category_logits' has 50 channels, metadata cml\.category_names"),
        ({"cml__flip_test": "yes"}, r"metadata cml\.flip_test='yes' must be 'true' or 'false'"),
    ],
)  # fmt: skip
def test_malformed_contract_is_named(model_path: Path, tmp_path: Path, changes: dict[str, str], message: str) -> None:
    bad = with_metadata(model_path, tmp_path / "odd.onnx", **changes)
    with pytest.raises(ValueError, match=r"odd\.onnx: .*" + message):
        OnnxLandmarkDetector(bad)


# ------------------------------------------------------------------------------------------------- inputs
@pytest.mark.parametrize(
    ("image", "message"),
    [
        (np.zeros((48, 64), np.uint8), r"image must be \(H, W, 3\) uint8 RGB, got \(48, 64\) uint8"),
        (np.zeros((48, 64, 4), np.uint8), r"got \(48, 64, 4\) uint8"),
        (np.zeros((48, 64, 3), np.float32), r"got \(48, 64, 3\) float32"),
        (np.zeros((0, 64, 3), np.uint8), r"image is empty \(64x0 pixels\)"),
        ([[[0, 0, 0]]], r"image must be an \(H, W, 3\) uint8 RGB array, got list"),
    ],
)
def test_bad_images_are_refused(detector: OnnxLandmarkDetector, image: object, message: str) -> None:
    with pytest.raises(ValueError, match="detect: .*" + message):
        detector.detect(image)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("batch", "message"),
    [
        (np.zeros((3, SIZE, SIZE), np.float32), r"got \(3, 64, 64\)"),
        (np.zeros((1, 3, 32, 32), np.float32), r"got \(1, 3, 32, 32\)"),
        (np.zeros((1, SIZE, SIZE, 3), np.float32), r"got \(1, 64, 64, 3\)"),
        (np.zeros((0, 3, SIZE, SIZE), np.float32), r"with B >= 1, got \(0, 3, 64, 64\)"),
        (np.full((1, 3, SIZE, SIZE), "0"), r"batch must be real numbers \(float32\), got dtype <U1"),
    ],
)
def test_bad_batches_are_refused(detector: OnnxLandmarkDetector, batch: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=r"run: .*" + message):
        detector.run(batch)


def test_the_runner_crops_as_training_does_and_refuses_a_bbox_outside(detector: OnnxLandmarkDetector) -> None:
    """detect() feeds the network exactly the training crop (cml.data.preprocess): the bbox enlarged by the
    contract's factor, bilinear, black past the image edge, so a bbox partly outside is padded, not clipped."""
    image = np.random.default_rng(3).integers(0, 256, (80, 100, 3), dtype=np.uint8)
    bbox = np.array([-20.4, 30.0, 60.2, 95.0])
    x, affine = detector.preprocess(image, bbox)
    assert detector.contract.bbox_enlarge == DEFAULT_BBOX_ENLARGE
    crop, want = crop_bbox(image, bbox, (SIZE, SIZE), DEFAULT_BBOX_ENLARGE)
    np.testing.assert_array_equal(affine, want)
    np.testing.assert_allclose(x, detector.contract.normalise(crop))
    assert (crop[:, :8] == 0).all()  # left of the image: black, as in training
    det = detector.detect(image, bbox)
    cx, cy, bw, bh = 19.9, 62.5, 80.6 * DEFAULT_BBOX_ENLARGE, 65.0 * DEFAULT_BBOX_ENLARGE
    np.testing.assert_allclose(det.bbox, [cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], atol=1e-4)
    assert np.all((det.landmarks >= det.bbox[:2] - 0.5) & (det.landmarks <= det.bbox[2:] + 0.5))
    for bbox, message in [
        ([120, 0, 150, 50], r"bbox \[120\.0, 0\.0, 150\.0, 50\.0\] lies outside the 100x80 image"),
        ([-50, -40, -10, -1], r"lies outside the 100x80 image"),
        ([40, 10, 20, 50], r"bbox \[40\.0, 10\.0, 20\.0, 50\.0\] has no area \(needs x2 > x1 and y2 > y1\)"),
        ([10, 10, 10, 50], r"has no area"),
        ([0, 0, np.nan, 50], r"bbox must be 4 finite numbers \(x1, y1, x2, y2\)"),
        ([0, 0, 50], r"bbox must be 4 finite numbers"),
        (["a", 0, 50, 50], r"bbox must be 4 finite numbers"),
    ]:  # fmt: skip
        with pytest.raises(ValueError, match="detect: .*" + message):
            detector.detect(image, np.array(bbox, dtype=object) if isinstance(bbox[0], str) else np.array(bbox))
