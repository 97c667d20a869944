"""The torch Dataset: crop/resize geometry, heatmap targets, per-item augmentation streams, bad-sample policy."""

from __future__ import annotations

from pathlib import Path

import albumentations as A
import cv2
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from cml.data.dataset import LandmarkDataset, collate_skip, record_problems
from cml.data.errors import DataError, ProblemReport
from cml.data.schema import Annotation
from cml.data.tables import IMAGE_MEAN, IMAGE_STD


def dotted_annotation(tmp_path: Path, name: str, seed: int) -> Annotation:
    rng = np.random.default_rng(seed)
    h, w = 180, 240
    img = np.zeros((h, w, 3), np.uint8)
    bbox = np.array([40, 30, 200, 160], np.float32)
    lms = np.stack([rng.uniform(50, 190, 8), rng.uniform(40, 150, 8)], 1).astype(np.float32)
    for x, y in lms:
        cv2.circle(img, (round(x), round(y)), 2, (255, 255, 255), -1)
    p = tmp_path / f"{name}.png"
    cv2.imwrite(str(p), img)
    vis = np.ones(8, np.uint8)
    vis[5] = 0
    return Annotation(image_path=p, landmarks=lms, visible=vis, in_picture=np.ones(8, np.uint8), bbox=bbox,
                      category=17, source=str(p))  # fmt: skip


def test_crop_resize_puts_landmarks_on_their_pixels_and_heatmaps_decode_back(tmp_path: Path) -> None:
    ann = dotted_annotation(tmp_path, "a", 0)
    ds = LandmarkDataset([ann], input_size=(96, 128), heatmap_size=(48, 64), sigma=1.5, bbox_enlarge=1.2)
    item = ds[0]
    assert item["image"].shape == (3, 128, 96) and item["heatmaps"].shape == (8, 64, 48)
    img = item["image"].numpy().transpose(1, 2, 0) * np.array(IMAGE_STD) + np.array(IMAGE_MEAN)
    lms = item["landmarks"].numpy()
    for x, y in lms:  # each landmark sits on its (bright) dot
        assert img[round(y), round(x)].mean() > 0.5
    assert item["visible"].tolist() == [1, 1, 1, 1, 1, 0, 1, 1]
    dec = ds.codec.decode(item["heatmaps"].numpy())
    v = item["visible"].numpy() > 0
    assert np.abs(dec.positions[v] - lms[v]).max() < 0.05
    assert item["heatmaps"][5].max() == 0 and item["category"].item() == 17


def _augment() -> A.Compose:
    return A.Compose(
        [A.Affine(rotate=(-60, 60), translate_px=(-10, 10), p=1.0)],
        keypoint_params=A.KeypointParams(format="xy", remove_invisible=False),
        bbox_params=A.BboxParams(format="pascal_voc", label_fields=[]),
    )


def test_same_seed_same_epoch_whatever_the_workers_and_different_epochs_differ(tmp_path: Path) -> None:
    anns = [dotted_annotation(tmp_path, f"s{i}", i) for i in range(6)]

    def run(workers: int, epoch: int, seed: int = 7) -> torch.Tensor:
        ds = LandmarkDataset(anns, input_size=(64, 64), augment=_augment(), seed=seed)
        ds.set_epoch(epoch)
        loader = DataLoader(ds, batch_size=3, num_workers=workers, collate_fn=collate_skip)
        return torch.cat([b["landmarks"] for b in loader])

    a = run(0, 0)
    np.testing.assert_array_equal(a, run(2, 0))  # worker count does not change the stream
    assert not torch.equal(a, run(0, 1))  # each epoch draws anew
    assert not torch.equal(a, run(0, 0, seed=8))
    # the items within a batch draw different augmentations (no copied state across items/workers)
    first = run(2, 0)
    moved = first - torch.stack([torch.from_numpy(x.landmarks) for x in anns])
    assert len({round(float(m.abs().sum()), 3) for m in moved}) > 1


def test_landmark_leaving_the_image_becomes_invisible_but_is_kept(tmp_path: Path) -> None:
    ann = dotted_annotation(tmp_path, "b", 1)
    shift = A.Compose(
        [A.Affine(translate_px={"x": 40, "y": 0}, p=1.0)],
        keypoint_params=A.KeypointParams(format="xy", remove_invisible=False),
        bbox_params=A.BboxParams(format="pascal_voc", label_fields=[]),
    )
    ds = LandmarkDataset([ann], input_size=(64, 64), augment=shift)
    item = ds[0]
    lms = item["landmarks"].numpy()
    assert lms.shape == (8, 2)
    out = lms[:, 0] > 63
    assert out.any()
    assert item["visible"].numpy()[out].sum() == 0 and item["in_picture"].numpy()[out].sum() == 0


def test_corrupt_image_raises_or_is_skipped_and_reported(tmp_path: Path) -> None:
    anns = [dotted_annotation(tmp_path, f"c{i}", i) for i in range(4)]
    anns[2].image_path.write_bytes(b"garbage")
    strict = LandmarkDataset(anns, input_size=(32, 32))
    with pytest.raises(DataError, match="c2.png: image file is corrupt"):
        strict[2]
    lenient = LandmarkDataset(anns, input_size=(32, 32), on_error="skip")
    report = ProblemReport()
    n = 0
    for batch in DataLoader(lenient, batch_size=2, num_workers=2, collate_fn=collate_skip):
        record_problems(batch, report)
        n += len(batch.get("index", []))
    assert n == 3 and len(report.errors) == 1 and report.errors[0].where.endswith("c2.png")
