"""cml-synth writes an In-Lab CSV dataset the reader parses; deterministic and resumable."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cml.data.inlab import CSV_COLUMNS
from cml.robot.sim.synth import SynthConfig, generate, main


def _config(out: Path, **kw: object) -> SynthConfig:
    base: dict[str, object] = dict(out_dir=str(out), count=3, seed=11, width_px=160, height_px=120,
                                   garments=("tee", "towel", "shorts"), spacing_m=0.06)  # fmt: skip
    base.update(kw)
    return SynthConfig(**base)  # type: ignore[arg-type]


def test_dataset_is_readable_deterministic_and_resumable(tmp_path: Path) -> None:
    a = tmp_path / "a"
    manifest = generate(_config(a))
    assert manifest["left_right"] == "image" and manifest["count"] == 3 and manifest["generated_now"] == 3
    rows = list(csv.DictReader((a / "info.csv").open()))
    assert next(csv.reader((a / "info.csv").open())) == CSV_COLUMNS  # the In-Lab header, from cml.data.inlab
    assert [r["image_name"] for r in rows] == ["000000.jpg", "000001.jpg", "000002.jpg"]
    for r in rows:
        rec = json.loads((a / "gt" / (Path(r["image_name"]).stem + ".json")).read_text())
        for k, key in enumerate(("lc", "rc", "ls", "rs", "lw", "rw", "lh", "rh")):
            vis = float(r[f"lm_{key}_vis"])
            assert vis == rec["landmarks_visible"][k]
            expect = rec["landmarks_px"][k] if vis else [0.0, 0.0]  # hidden landmarks are written as 0, 0
            assert [float(r[f"lm_{key}_x"]), float(r[f"lm_{key}_y"])] == pytest.approx(expect, abs=0.01)
        assert float(r["category_label"]) == rec["category"]
        assert (a / "depth" / f"{Path(r['image_name']).stem}.png").is_file()
    # Resume: nothing is regenerated, existing files are untouched, info.csv is rewritten whole.
    stamp = (a / "images" / "000001.jpg").stat().st_mtime_ns
    assert generate(_config(a))["generated_now"] == 0
    assert (a / "images" / "000001.jpg").stat().st_mtime_ns == stamp
    (a / "gt" / "000002.json").unlink()
    assert generate(_config(a))["generated_now"] == 1
    # Same seed elsewhere, other worker count: identical vertices and pixels.
    b = tmp_path / "b"
    generate(_config(b, workers=2))
    for i in range(3):
        ra, rb = (json.loads((d / "gt" / f"{i:06d}.json").read_text()) for d in (a, b))
        assert ra["vertices_sha256"] == rb["vertices_sha256"] and ra["rgb_sha256"] == rb["rgb_sha256"]
    with pytest.raises(ValueError, match="other settings"):
        generate(_config(a, seed=12))


def test_reader_parses_the_output(tmp_path: Path) -> None:
    inlab = pytest.importorskip("cml.data.inlab")
    import cv2

    generate(_config(tmp_path, count=2, mode="geometric"))
    anns = inlab.read_inlab(tmp_path / "info.csv", left_right="image")
    assert len(anns) == 2
    for ann in anns:
        img = cv2.imread(str(ann.image_path))
        assert img is not None and img.shape == (120, 160, 3)
        x1, y1, x2, y2 = ann.bbox
        mask = cv2.imread(str(tmp_path / "masks" / f"{Path(ann.image_path).stem}.png"), cv2.IMREAD_GRAYSCALE)
        assert mask is not None
        ys, xs = np.nonzero(mask)
        assert (x1, y1, x2, y2) == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        # Visible landmarks lie on the garment (outline corners: within a pixel of the mask).
        near = cv2.dilate(mask, np.ones((3, 3), np.uint8))
        vis = ann.visible > 0
        assert vis.sum() >= 2
        assert np.all(near[np.round(ann.landmarks[vis, 1]).astype(int), np.round(ann.landmarks[vis, 0]).astype(int)])


def test_bad_arguments_are_refused(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        main([str(tmp_path), "--mode", "magic"])
    with pytest.raises(ValueError, match="garments must be"):
        generate(_config(tmp_path, garments=("hat",)))


@pytest.mark.slow
def test_physical_mode_writes_crumpled_and_hanging_samples(tmp_path: Path) -> None:
    manifest = generate(_config(tmp_path, count=8, mode="physical"))
    states = manifest["counts"]["state"]  # type: ignore[index]
    assert set(states) == {"crumbled", "hanging"} and sum(states.values()) == 8
    for i in range(8):
        rec = json.loads((tmp_path / "gt" / f"{i:06d}.json").read_text())
        assert (rec["camera"] == "front") == (rec["state"] == "hanging")


def test_realistic_mode_renders_both_robot_scenes_with_exact_landmarks(tmp_path: Path) -> None:
    from cml.data.inlab import read_inlab

    manifest = generate(_config(tmp_path, count=6, mode="realistic", garments=("tee", "trousers")))
    assert manifest["spacing_m"] == 0.06 and manifest["mode"] == "realistic"
    scenes = set()
    for i in range(6):
        rec = json.loads((tmp_path / "gt" / f"{i:06d}.json").read_text())
        scenes.add(rec["table_pattern"])
        assert (rec["camera"] == "front") == (rec["state"] == "hanging") == (rec["table_pattern"] == "scene:lab")
        assert rec["garment_pattern"].startswith("cloth:")
        # Every visible landmark lies on the rendered garment (mask), within a pixel.
        import cv2

        mask = cv2.imread(str(tmp_path / "masks" / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE) > 0
        mask = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        for (u, v), vis in zip(rec["landmarks_px"], rec["landmarks_visible"], strict=True):
            if vis:
                assert mask[int(round(v)), int(round(u))], (i, u, v)
    assert scenes == {"scene:lab", "scene:floor"}
    assert len(read_inlab(tmp_path / "info.csv", left_right="image")) == 6


@pytest.mark.data
def test_the_realism_contact_sheet_puts_renderings_beside_the_real_images(tmp_path: Path, shared_data: Path) -> None:
    from cml.robot.sim.contact_sheet import render_realism_sheet

    root = tmp_path / "real"
    generate(_config(root, count=10, mode="realistic", garments=("tee", "trousers")))
    sheet = render_realism_sheet(root, shared_data, per_row=2, tile_px=(80, 60))
    assert sheet.shape == (4 * 60, 2 * 80, 3)
    for row in range(4):
        assert sheet[row * 60 : (row + 1) * 60].std() > 5  # every row holds images, none is blank
    with pytest.raises(FileNotFoundError, match="no images for the row"):
        render_realism_sheet(root, tmp_path / "nowhere", per_row=2)
