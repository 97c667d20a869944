"""One preprocessing contract: the robot runner on raw images agrees with the PyTorch evaluation path."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from cml.data.inlab import read_inlab
from cml.data.preprocess import Preprocess
from cml.models import build_model
from cml.robot.perception import OnnxLandmarkDetector
from cml.train.builders import make_dataset
from cml.train.evaluate import make_loader, predict, predict_detector, torch_forward
from cml.train.export import export_onnx


@pytest.mark.data
@pytest.mark.parametrize("flip_test", [False, True], ids=["one-pass", "flip-test"])
def test_detect_on_raw_inlab_images_matches_the_pytorch_path(inlab_csv: Path, tmp_path: Path, flip_test: bool) -> None:
    """On the real In-Lab images, ``OnnxLandmarkDetector.detect(image, bbox)`` and the batched PyTorch evaluation
    of the same model give the same landmarks within 0.5 px (in the network's crop frame), with and without the
    test-time flip the exported model records."""
    torch.manual_seed(0)
    model = build_model("small", input_size=128).eval()
    with torch.no_grad():  # sharpen the untrained maps so their peaks are well separated
        model.landmark_branch.to_heatmaps.weight.mul_(50.0)
    contract = Preprocess(input_size=128, heatmap_output="spatial_softmax", flip_test=flip_test)
    path = export_onnx(model, tmp_path / "m.onnx", input_size=128, preprocess=contract)
    detector = OnnxLandmarkDetector(path)
    assert detector.contract == contract and detector.flip_test is flip_test
    cfg = OmegaConf.create({"model": {"input_size": 128, "heatmap_output": "spatial_softmax", "heatmap_stride": 1},
                            "data": {"sigma": 3.0, "bbox_enlarge": 1.1, "heatmap_size": None, "on_error": "raise"},
                            "seed": 0})  # fmt: skip
    ds = make_dataset(cfg, read_inlab(inlab_csv, left_right="wearer"), train=False)
    assert ds.preprocess == dataclasses.replace(contract, flip_test=False)  # the crop is the same either way
    torch_pred = predict(torch_forward(model, torch.device("cpu"), flip_test), make_loader(ds, 8), ds.codec)
    robot_pred = predict_detector(detector, ds)
    assert len(robot_pred.index) == len(torch_pred.index) == 20
    gap = np.linalg.norm(robot_pred.landmarks - torch_pred.landmarks, axis=-1)
    assert gap.max() < 0.5, gap.max()
    np.testing.assert_allclose(robot_pred.uncertainty, torch_pred.uncertainty, rtol=0.02, atol=0.05)
