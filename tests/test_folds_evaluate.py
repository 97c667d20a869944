"""Fold evaluation: the scores, the summary, the cml-eval-folds CLI, and robustness on the real captures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cml.classic.folds import generate_scene
from cml.classic.folds.evaluate import (
    edge_on_crease,
    main,
    run_benchmark,
    run_real,
    score_detection,
    summarise,
    summary_table,
    undirected_angle_deg,
)
from cml.paths import shared_data_root


def test_do_nothing_scores_the_folded_silhouette() -> None:
    s = generate_scene("towel_single", 0, seed=0)
    m = score_detection(s, None, None)
    folded, unfolded = s.count_folded > 0, s.count_unfolded > 0
    assert m["iou"] == pytest.approx((folded & unfolded).sum() / (folded | unfolded).sum())
    assert m["success"] == 0 and np.isnan(m["angle_deg"])


def test_pick_off_the_flap_moves_nothing() -> None:
    s = generate_scene("towel_single", 0, seed=0)
    ys, xs = np.nonzero(s.garment & ~s.flap)
    pick = np.array([xs[0], ys[0]], np.float64)
    m = score_detection(s, pick, pick + 50 * s.unfold_dir_px)
    assert m["pick_on_flap"] == 0 and m["iou"] == pytest.approx(score_detection(s, None, None)["iou"])
    assert m["angle_deg"] < 10  # the direction is still scored


def test_exact_undo_gains_over_doing_nothing() -> None:
    s = generate_scene("tee_single", 1, seed=0)
    ys, xs = np.nonzero(s.flap)
    k = len(xs) // 2
    pick = np.array([xs[k], ys[k]], np.float64)
    nothing = score_detection(s, None, None)
    assert nothing["iou_gain"] == 0.0 and np.isnan(nothing["crease_edge"])
    m = score_detection(s, pick, pick + 40 * s.unfold_dir_px)  # the right direction, not the right distance
    assert m["iou_gain"] == pytest.approx(m["iou"] - nothing["iou"]) and m["angle_deg"] < 1.0


def test_crease_edge_is_the_polygon_edge_along_the_true_fold() -> None:
    s = generate_scene("towel_single", 0, seed=0)
    a, b = s.fold_line_px.astype(np.float64)
    t = (b - a) / np.linalg.norm(b - a)
    ys, xs = np.nonzero(s.flap)
    on_line = a + float((np.array([xs.mean(), ys.mean()]) - a) @ t) * t  # the crease's point nearest the flap
    crease = np.stack([on_line - 20 * t, on_line + 20 * t])
    assert edge_on_crease(s, crease)
    normal = np.array([-t[1], t[0]])
    assert not edge_on_crease(s, crease + 12 * normal)  # parallel, but off the crease
    rotated = np.stack([on_line - 20 * normal, on_line + 20 * normal])
    assert not edge_on_crease(s, rotated)  # through the crease, but across it
    assert not edge_on_crease(s, crease + 400 * t)  # on the fold line, far from the flap


def test_undirected_angle() -> None:
    assert undirected_angle_deg(np.array([1.0, 0.0]), np.array([-1.0, 0.0])) == pytest.approx(0.0)
    assert undirected_angle_deg(np.array([1.0, 0.0]), np.array([1.0, 1.0])) == pytest.approx(45.0)


def test_summary_rows_and_table() -> None:
    records = run_benchmark(2, seed=0, scene_types=["towel_single"], methods=("improved", "do-nothing"))
    assert len(records) == 4
    rows = summarise(records)
    assert {(r["scene_type"], r["method"]) for r in rows} == {
        ("towel_single", "improved"), ("towel_single", "do-nothing"), ("all", "improved"), ("all", "do-nothing")
    }
    table = summary_table(rows)
    assert table.splitlines()[0].startswith("| scene_type | method | n |") and "| do-nothing | 2 | — | — |" in table
    improved = next(r for r in rows if r["method"] == "improved" and r["scene_type"] == "all")
    ok = sum(float(r["angle_deg"]) <= 20.0 for r in records if r["method"] == "improved")
    assert improved["direction_ok"] == ok / 2
    near = sum(float(r["angle_deg"]) <= 45.0 for r in records if r["method"] == "improved")
    assert improved["direction_45"] == near / 2 and improved["direction_45"] >= improved["direction_ok"]
    crease = [float(r["crease_edge"]) for r in records if r["method"] == "improved"]
    assert improved["crease_edge"] == sum(crease) / 2 and all(c in (0.0, 1.0) for c in crease)
    assert "crease edge chosen %" in table.splitlines()[0] and "IoU gain over do-nothing" in table.splitlines()[0]


def test_axis_folds_are_their_own_rows() -> None:
    records = run_benchmark(1, seed=0, scene_types=["towel_single", "tee_axis"], methods=("do-nothing",))
    assert [r["geometry"] for r in records] == ["random", "axis"]
    assert {r["geometry"] for r in summarise(records, "geometry")} == {"random", "axis", "all"}


def test_cli_writes_metrics_and_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--n", "1", "--types", "tee_single", "--no-real", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["n_per_type"] == 1
    methods = {r["method"] for r in metrics["by_scene_type"]}
    assert methods == {"paper", "improved", "do-nothing", "paper+oracle", "improved+oracle"}
    table = (tmp_path / "table.md").read_text()
    assert "| tee_single | paper | 1 |" in table and "| tee_single | paper | 1 |" in printed
    assert (tmp_path / "gallery_synthetic.png").stat().st_size > 10_000


def test_cli_rewrites_the_generated_doc_sections(tmp_path: Path) -> None:
    docs = tmp_path / "docs"
    docs.mkdir()
    hand = "# Folds\n\nprose\n<!-- begin folds-synthetic -->\nold table\n<!-- end folds-synthetic -->\nmore prose\n"
    (docs / "folds.md").write_text(hand)
    assert main(["--n", "1", "--types", "towel_axis", "--methods", "do-nothing", "--no-real", "--out",
                 str(tmp_path / "out"), "--docs", str(docs)]) == 0  # fmt: skip
    text = (docs / "folds.md").read_text()
    assert "old table" not in text and text.startswith("# Folds\n\nprose\n") and text.endswith("more prose\n")
    assert "`cml-eval-folds --n 1 --seed 0 --no-real`: 1 records" in text
    assert (tmp_path / "out" / "table.md").read_text() in text
    assert (docs / "folds_gallery_synthetic.png").stat().st_size > 10_000


def test_cli_rejects_unknown_scene_type(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        main(["--types", "hat_single", "--out", str(tmp_path)])


@pytest.mark.data
def test_real_captures_get_a_pick_and_place_on_the_table(tmp_path: Path) -> None:
    root = shared_data_root()
    if not (root / "uc3m-textiles").is_dir():
        pytest.skip(f"real captures not found under {root} (set CML_SHARED_DATA)")
    real = run_real(root, tmp_path, tile_px=160)
    names = [c["name"] for c in real["captures"]]
    assert len([n for n in names if not n.startswith("ctu_")]) == 29
    assert real["all_pick_place_on_table"]
    for method in ("paper", "improved"):
        assert (tmp_path / f"gallery_real_{method}.png").is_file()
    if (root / "ctu-samples" / "cloA02321.yaml").is_file():
        ctu = real["ctu"]
        assert ctu is not None and len(ctu["improved"]["angle_to_fold_normals_deg"]) == 2


@pytest.mark.slow
def test_improved_beats_paper_and_do_nothing_on_the_benchmark() -> None:
    records = run_benchmark(10, seed=2, methods=("paper", "improved", "do-nothing"))
    rows = {r["method"]: r for r in summarise(records) if r["scene_type"] == "all"}
    assert rows["do-nothing"]["success"] == 0.0
    assert rows["improved"]["success"] >= 0.5
    assert rows["improved"]["success_ci"][0] > rows["paper"]["success_ci"][1]


def test_cli_needs_an_output_folder() -> None:
    with pytest.raises(SystemExit):
        main(["--n", "1", "--no-real"])


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--methods", "bogus"], "unknown method(s) ['bogus']; known: "),
        (["--data-root", "/nowhere/datasets"], "--data-root /nowhere/datasets is not a folder"),
    ],
)
def test_cml_eval_folds_refuses_a_bad_request_before_any_work(
    args: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An unknown method or a data root the user named that does not exist: exit 2, one message, no traceback."""
    from cml.classic.folds.evaluate import main

    with pytest.raises(SystemExit) as stop:
        main(["--out", str(tmp_path / "out"), "--n", "1", *args])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert f"cml-eval-folds: error: {says}" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()  # nothing was written
