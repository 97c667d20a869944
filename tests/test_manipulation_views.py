"""``cml-synth-views``: training samples of the policy's own network input (the garment's box in the virtual view)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from cml.data.readers import read_dataset
from cml.robot.manipulation.analysis import make_view
from cml.robot.manipulation.config import load_config
from cml.robot.manipulation.views import MIN_WORLD_SEED, ViewsConfig, generate, main, render_view


@pytest.fixture(scope="module")
def views(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("views")
    generate(ViewsConfig(str(out), count=4, seed=3))
    return out


def test_views_are_read_as_a_dataset_with_the_policy_box_and_hidden_landmarks_marked(views: Path) -> None:
    manifest = json.loads((views / "manifest.json").read_text())
    assert manifest["generator"] == "cml-synth-views" and manifest["left_right"] == "image"
    anns = read_dataset(views)
    assert len(anns) == 4
    policy, _ = load_config()
    for ann in anns:
        rec = json.loads((views / "gt" / f"{Path(ann.image_path).stem}.json").read_text())
        image = cv2.imread(str(ann.image_path))
        assert image.shape[:2] == (policy.view_size_px, policy.view_size_px)
        assert rec["world_seed"] >= MIN_WORLD_SEED
        np.testing.assert_allclose(ann.bbox, rec["bbox"], atol=0.01)
        vis = np.asarray(rec["landmarks_visible"], bool)
        np.testing.assert_allclose(ann.landmarks[vis], np.asarray(rec["landmarks_px"])[vis], atol=0.01)
        assert not np.any(ann.visible[~vis] > 0)


def test_a_flat_garment_view_puts_each_landmark_where_the_policy_maps_it_back_to_the_table(tmp_path: Path) -> None:
    # The sample's landmarks are the camera's true landmark pixels warped into the view: mapped onto the table as the
    # analysis maps the network's output, they land on the simulator's true landmarks (the flat garment lies on the
    # view's plane), so a network trained on them is trained on the positions the policy acts on.
    policy, _ = load_config()
    cfg = ViewsConfig(str(tmp_path), count=1, seed=0, garments=("tee",), random_look=0.0, max_pulls=0)
    for index in range(40):  # the first sample of the stream that is flat
        rec = render_view(cfg, index, policy)
        if rec["state"] == "flat":
            break
    else:
        pytest.fail("no flat sample in 40 draws")
    lm = np.asarray(rec["landmarks_px"], np.float64)
    vis = np.asarray(rec["landmarks_visible"], bool)
    truth = np.asarray([p if p is not None else [np.nan] * 3 for p in rec["landmarks_xyz"]], np.float64)
    on_table = make_view(policy).to_table_m(lm[vis])[:, :2]
    assert vis.sum() >= 6
    assert np.abs(on_table - truth[vis, :2]).max() < 0.005


def test_samples_are_a_function_of_seed_and_index(views: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    generate(ViewsConfig(str(again), count=2, seed=3))
    for i in range(2):
        a = json.loads((views / "gt" / f"{i:06d}.json").read_text())
        b = json.loads((again / "gt" / f"{i:06d}.json").read_text())
        assert a == b
        assert (views / "images" / a["image_name"]).read_bytes() == (again / "images" / b["image_name"]).read_bytes()


def test_a_folder_made_with_other_settings_is_refused_and_bad_arguments_are_usage_errors(
    views: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ValueError, match="other settings"):
        generate(ViewsConfig(str(views), count=4, seed=4))
    with pytest.raises(SystemExit) as e:
        main([str(views / "x"), "--random-look", "2"])
    assert e.value.code == 2
    assert "random_look" in capsys.readouterr().err
