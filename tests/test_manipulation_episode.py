"""Closed-loop episodes in a small garment world: success judged from the true landmarks, refused commands never
move anything, and the episode log and GIF of cml-manipulate."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cml.robot.interface import Observation, Workspace
from cml.robot.manipulation.analysis import Percept
from cml.robot.manipulation.config import OracleConfig, StretchConfig, load_config
from cml.robot.manipulation.episode import run_episode
from cml.robot.manipulation.evaluate import OURS, build_world, reset_world
from cml.robot.manipulation.oracle import OraclePerception
from cml.robot.manipulation.templates import Template, load_templates


@pytest.fixture(scope="module")
def setup() -> tuple[StretchConfig, OracleConfig, dict[str, Template]]:
    config, oracle = load_config()
    return config, oracle, load_templates()


def test_folded_hem_reaches_success_with_oracle_perception(
    setup: tuple[StretchConfig, OracleConfig, dict[str, Template]], tmp_path: Path
) -> None:
    config, oracle, templates = setup
    cfg = replace(config, **OURS)
    world = build_world("tee", spacing_m=0.05)
    try:
        reset_world(world, "folded_hem", seed=0, flap="over")
        start = world.observe("top")
        assert start.landmarks_visible[[6, 7]].all()  # the hem lies folded over the garment
        perception = OraclePerception(oracle, cfg.view_px_per_m, np.random.default_rng([0, 1]))
        res = run_episode(world, perception, templates, cfg, np.random.default_rng([0, 2]), out_dir=tmp_path)
    finally:
        world.close()
    assert res.outcome == "success" and res.true_success and not res.false_success
    assert res.steps <= 10 and res.final_true_m < res.initial_true_m
    # the log: one line per analysis, with the image, landmarks, uncertainties, mode, action and errors
    lines = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert len(lines) == res.steps + 1 and lines[-1]["mode"] == "success"
    assert all((tmp_path / e["image"]).is_file() for e in lines)
    assert {"landmarks_xy_m", "uncertainty_m2", "mode", "pick_xyz", "place_xyz", "true_errors_m"} <= set(lines[0])
    assert max(e for e in lines[-1]["true_errors_m"] if e is not None) <= cfg.tolerance_m
    pairs = [e for e in lines if e["partner"] >= 0]  # ours places with both hands
    assert pairs and all(e["mode"] == "place" and len(e["partner_place_xyz"]) == 3 for e in pairs)
    assert (tmp_path / "episode.gif").read_bytes()[:6] == b"GIF89a"
    # every landmark it carried was truly off its template position and seen where it lay (the oracle's 5 mm)
    carried = sum(1 + (e["partner"] >= 0) for e in lines if e["mode"] == "place")
    assert res.placed == carried >= 2 and res.placed_in_place == 0 and res.placed_misread == 0
    assert len(lines[0]["true_landmarks_xy_m"]) == 8


def test_placement_checks_count_landmarks_already_in_place_and_landmarks_seen_in_the_wrong_spot() -> None:
    from cml.robot.manipulation.episode import _placement_checks

    truth = np.full((8, 3), np.nan)
    truth[:4] = [[0.0, 0.0, 0.01], [0.3, 0.0, 0.01], [0.0, 0.4, 0.01], [0.3, 0.4, 0.01]]
    obs = Observation(rgb=np.zeros((4, 4, 3), np.uint8), depth=np.zeros((4, 4), np.float32),
                      intrinsics=np.eye(3), extrinsics=np.eye(4), landmarks_xyz=truth)  # fmt: skip
    believed = truth[:, :2].copy()
    believed[1] += [0.05, 0.0]  # seen 5 cm from where it lies
    believed[2] += [0.0, 0.02]  # 2 cm: within the 3 cm tolerance
    true_errors = np.array([0.01, 0.10, 0.04, 0.03, np.nan, np.nan, np.nan, np.nan])
    assert _placement_checks([0], believed, obs, true_errors, 0.03) == (1, 0)  # in place, seen right
    assert _placement_checks([1, 2], believed, obs, true_errors, 0.03) == (0, 1)
    assert _placement_checks([3], believed, obs, true_errors, 0.03) == (1, 0)  # exactly at the tolerance: in place
    no_truth = replace(obs, landmarks_xyz=None)
    assert _placement_checks([0, 1], believed, no_truth, None, 0.03) == (0, 0)


def test_a_short_flap_opens_in_one_two_hand_carry_at_the_episodes_speed() -> None:
    """A towel's hem folded over (a 7.5 cm flap): both hem corners carried along the arc to where they lie flat open
    the flap and leave the rest of the towel in place. At 1 m/s the soft grasp trails the gripper by about 4 cm and
    the carry dragged the whole towel instead (its top corners 4-14 cm off on seeds 0-4, docs/stretching.md)."""
    world = build_world("towel", spacing_m=0.05)
    try:
        world.reset("flat", seed=0)
        flat = world.landmarks_xyz()
        reset_world(world, "folded_hem", seed=100, flap="over")
        lm = world.landmarks_xyz()
        rel = np.flatnonzero(np.isfinite(flat[:, 0]))
        flap = rel[np.linalg.norm(lm[rel, :2] - flat[rel, :2], axis=1) > 0.05]
        assert list(flap) == [6, 7]  # the hem corners lie folded over, the top corners flat
        world.pick_place_pair(lm[flap], flat[flap], [0.08, 0.08], arc=True)
        after = world.landmarks_xyz()
    finally:
        world.close()
    assert np.linalg.norm(after[rel, :2] - flat[rel, :2], axis=1).max() < 0.01


def test_sim_named_folded_hem_hides_the_hem_and_the_policy_does_not_stop(
    setup: tuple[StretchConfig, OracleConfig, dict[str, Template]],
) -> None:
    config, oracle, templates = setup
    cfg = replace(config, **OURS, max_steps=2)
    world = build_world("towel", spacing_m=0.05)
    try:
        reset_world(world, "folded_hem", seed=0)
        perception = OraclePerception(oracle, cfg.view_px_per_m, np.random.default_rng(0))
        res = run_episode(world, perception, templates, cfg, np.random.default_rng(0))
    finally:
        world.close()
    # a hem landmark stays hidden under the tucked flap: the policy never believes in success meanwhile
    assert not all(res.log[0].certain[6:8]) and res.log[0].mode in ("stretch", "place")
    assert not res.true_success and res.outcome == "step_limit" and not res.false_success


class OffClothPerception:
    """Reports the towel's landmarks certain, but the right hem 25 cm to the side of the cloth."""

    def __init__(self, inner: OraclePerception) -> None:
        self.inner = inner

    def perceive(self, view_rgb: np.ndarray, bbox_px: np.ndarray, observation: Observation,
                 camera_to_view: np.ndarray) -> Percept:  # fmt: skip
        p = self.inner.perceive(view_rgb, bbox_px, observation, camera_to_view)
        lm = p.landmarks_px.copy()
        lm[7] += [0.25 * self.inner.px_per_m, 0.0]
        return replace(p, landmarks_px=lm)


@pytest.mark.parametrize("where", ["motion check", "robot"])
def test_refused_commands_never_move_anything(
    setup: tuple[StretchConfig, OracleConfig, dict[str, Template]], where: str
) -> None:
    config, oracle, templates = setup
    cfg = replace(config, **OURS)
    world = build_world("towel", spacing_m=0.05)
    try:
        reset_world(world, "flat", seed=0)
        perception = OraclePerception(oracle, cfg.view_px_per_m, np.random.default_rng(0))
        if where == "motion check":  # a box too low for the carry: the episode's check refuses before sending
            world.workspace = Workspace(min_xyz_m=(-0.6, -0.6, -0.01), max_xyz_m=(0.6, 0.6, 0.05))
            cfg = replace(cfg, stretch_lift_m=0.06, lift_m=0.06)
            reset_world(world, "folded_hem", seed=0)
        else:  # a landmark seen beside the cloth: the robot finds nothing to grasp and refuses
            perception = OffClothPerception(perception)  # type: ignore[assignment]
        before_v, before_t = world.vertices(), world.sim_time_s
        res = run_episode(world, perception, templates, cfg, np.random.default_rng(0))
        after_v, after_t = world.vertices(), world.sim_time_s
    finally:
        world.close()
    assert res.outcome == "refused" and res.steps == 0 and not res.refused_moved
    assert ("before sending" in res.reason) == (where == "motion check")
    assert ("no cloth" in res.reason) == (where == "robot")
    assert after_t == before_t and np.array_equal(after_v, before_v)


def test_network_rows_plug_in_through_an_onnx_path(
    setup: tuple[StretchConfig, OracleConfig, dict[str, Template]], tmp_path: Path
) -> None:
    """Plumbing only: a tiny UNTRAINED export drives the analysis and one policy step (never used for figures)."""
    from cml.models import build_model
    from cml.robot.manipulation.evaluate import make_perception
    from cml.train.export import export_onnx

    config, oracle, templates = setup
    path = export_onnx(build_model("small", input_size=64).eval(), tmp_path / "tiny.onnx", input_size=64)
    perception = make_perception(path, oracle, config, 0, sorted(templates))
    world = build_world("towel", spacing_m=0.05)
    try:
        reset_world(world, "flat", seed=0)
        res = run_episode(world, perception, templates, replace(config, max_steps=1), np.random.default_rng(0))
    finally:
        world.close()
    step = res.log[0]
    assert len(step.landmarks_xy_m) == 8 and all(len(p) == 2 for p in step.landmarks_xy_m)
    assert step.mode in ("place", "stretch", "success") and step.category
    assert res.outcome in ("step_limit", "success", "stalled") and not res.refused_moved


def test_network_rows_with_the_category_given_use_the_garments_template(
    setup: tuple[StretchConfig, OracleConfig, dict[str, Template]], tmp_path: Path
) -> None:
    """The towel has no class the network could output: given, its category is ``none`` at every step."""
    from cml.models import build_model
    from cml.robot.manipulation.evaluate import default_runs, run_grid
    from cml.train.export import export_onnx

    config, oracle, templates = setup
    path = export_onnx(build_model("small", input_size=64).eval(), tmp_path / "tiny.onnx", input_size=64)
    runs = [r for r in default_runs(True) if r.name == "network, ours, flap over, category given"]
    assert len(runs) == 1 and not runs[0].classification
    records = run_grid(runs, {"crumbled": ("towel",)}, [0], replace(config, max_steps=1), oracle, templates, path,
                       progress=False)  # fmt: skip
    assert len(records) == 1 and records[0]["category_correct"] == 1.0


class _OneArmedRobot:
    """A robot without the two-handed command; observing it is an error (nothing may run)."""

    workspace = Workspace()

    def observe(self, camera: str = "top") -> Observation:
        raise AssertionError("observed a robot the episode should have refused")

    def pick_place(self, pick_xyz: np.ndarray, place_xyz: np.ndarray, lift_m: float = 0.1, arc: bool = False) -> None:
        raise AssertionError("moved")


def test_pair_placement_on_a_one_armed_robot_is_a_clear_error(
    setup: tuple[StretchConfig, OracleConfig, dict[str, Template]],
) -> None:
    config, oracle, templates = setup
    cfg = replace(config, **OURS)
    perception = OraclePerception(oracle, cfg.view_px_per_m, np.random.default_rng(0))
    with pytest.raises(TypeError, match="pair_placement: false"):
        run_episode(_OneArmedRobot(), perception, templates, cfg, np.random.default_rng(0))  # type: ignore[arg-type]


@pytest.mark.parametrize("speed", ["0", "1.5", "fast"])
def test_a_carry_speed_the_motion_check_refuses_is_a_usage_error(speed: str,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from cml.robot.manipulation.cli import manipulate_main
    from cml.robot.manipulation.evaluate import main

    for command in (main, manipulate_main):
        with pytest.raises(SystemExit) as stop:
            command(["--speed", speed])
        assert stop.value.code == 2 and "--speed" in capsys.readouterr().err
    with pytest.raises(ValueError, match="speed"):
        build_world("towel", speed_mps=float(speed) if speed != "fast" else -1.0)


def test_the_placement_table_pools_each_runs_placements() -> None:
    from cml.robot.manipulation.evaluate import placement_table

    records = [{"run": "a", "placed": 3, "placed_in_place": 1, "placed_misread": 2},
               {"run": "a", "placed": 1, "placed_in_place": 0, "placed_misread": 1},
               {"run": "b", "placed": 0, "placed_in_place": 0, "placed_misread": 0}]  # fmt: skip
    table = placement_table(records, ["a", "b"])
    cells = {line.split("|")[1].strip(): [c.strip() for c in line.strip("|").split("|")[1:]]
             for line in table.splitlines() if line.startswith("| a |") or line.startswith("| b |")}  # fmt: skip
    assert cells["a"] == ["2", "4", "1/4 = 25 % [5, 70]", "3/4 = 75 % [30, 95]"]
    assert cells["b"] == ["1", "0", "–", "–"]  # no placement: no rate
