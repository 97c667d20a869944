"""``cml-eval-manipulation``: the paper's grid of initial states x garments x seeds, scored closed-loop in the
garment world."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cml.errors import run_cli
from cml.markdown import MISSING, markdown_table
from cml.metrics import wilson_interval
from cml.robot.interface import Workspace
from cml.robot.manipulation.analysis import GivenCategory, OnnxPerception, Perception
from cml.robot.manipulation.config import OracleConfig, StretchConfig, load_config
from cml.robot.manipulation.episode import run_episode
from cml.robot.manipulation.oracle import OraclePerception, category_name
from cml.robot.manipulation.templates import Template, load_templates
from cml.robot.sim.garments import GARMENT_TYPES, make_garment
from cml.robot.sim.scene import Appearance, CameraSpec
from cml.robot.sim.states import jitter_fold, state_folds
from cml.robot.sim.world import GarmentWorld

#: The robot camera of the episodes: the simulator's ``top`` camera.
TOP_CAMERA = CameraSpec("top", (0.0, 0.0, 1.45), (0.0, 0.0, 0.0), 45.0)


#: The motion check of the episodes: the default box, except that the floor is 1 cm below the table top. Cloth in
#: contact rests with its vertex centres up to about 1 mm below ``z = 0`` (the 2 mm collision radius is soft), and the
#: default floor (``z >= 0``) refused the path from such a grasped vertex.
EPISODE_WORKSPACE = Workspace(min_xyz_m=(-0.6, -0.6, -0.01))


#: The gripper speed of the episodes' pick-and-place carries, m/s: a speed the simulator resolves. At the 10 ms
#: physics step the soft grasp (its time constant 20 ms, the shortest the step allows) trails a gripper by about
#: ``2 * speed * 0.02 s``: 4 cm at the world's default 1 m/s, where a towel's folded-over 7.5 cm flap lifted by its
#: corners dragged the whole towel along instead of opening (docs/stretching.md, rule 18); at 0.25 m/s about 1 cm,
#: and going slower (0.1 m/s) left ours' success counts on fresh seeds within chance (164 vs 163 of 180 folded).
EPISODE_SPEED_MPS = 0.25


def build_world(
    garment: str,
    spacing_m: float = 0.05,
    camera: CameraSpec = TOP_CAMERA,
    speed_mps: float = EPISODE_SPEED_MPS,
    appearance: Appearance | None = None,
) -> GarmentWorld:
    """A garment world with only the robot camera, :data:`EPISODE_WORKSPACE`, a 4 cm grasp radius (the 5 cm
    mesh leaves outline points up to 3.3 cm from the nearest vertex) and carries at ``speed_mps``; ``appearance``
    (default: the world's) is for training renderings (``cml-synth-views``), the grid keeps the default."""
    speed = EPISODE_WORKSPACE.check_speed(speed_mps)
    return GarmentWorld(make_garment(garment, spacing_m=spacing_m), cameras=(camera,), workspace=EPISODE_WORKSPACE,
                        grasp_radius_m=0.04, speed_mps=speed, appearance=appearance)  # fmt: skip


def speed_arg(text: str) -> float:
    """``--speed`` of the episode commands: a carry speed the episodes' motion check allows, m/s."""
    try:
        return EPISODE_WORKSPACE.check_speed(float(text))
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{text!r}: {e}") from None


FLAPS: tuple[str, ...] = ("under", "over")


def reset_world(world: GarmentWorld, state: str, seed: int, flap: str = "under", settle_s: float = 0.3) -> None:
    """The initial state of an episode: folded states with jittered fold lines (seeded), ``crumbled`` by drops.

    ``flap="under"`` is the simulator's named state (the flap tucked under, its landmarks hidden); ``"over"`` makes
    the same folds with the flap laid on top (its landmarks visible, mirrored), the other reading of a folded
    garment, staged by :meth:`GarmentWorld.stage_folds` as :meth:`GarmentWorld.reset` stages the named states (same
    fold lines and jitter, fold diameter ``2 * spacing / pi``, one fold at a time, the same settling).
    """
    if flap not in FLAPS:
        raise ValueError(f"flap must be one of {FLAPS}, got {flap!r}")
    folded = state.startswith("folded")
    if flap == "under" or not folded:
        world.reset(state, seed=seed, settle_s=settle_s, jitter=folded)
        return
    world.reset("flat", seed=seed, settle_s=0.0)
    rng = np.random.default_rng(seed)
    world.stage_folds([replace(jitter_fold(f, rng), under=False) for f in state_folds(world.garment, state)], settle_s)
    world.state = f"{state} (flap over)"


def episode_stream(garment: str, state: str, seed: int) -> list[int]:
    """The seed sequence of one episode's random streams: distinct per garment, state and seed, so that no two cells
    of the grid share their oracle's or policy's random numbers (the oracle draws with ``[*stream, 1]``, the policy
    with ``[*stream, 2]``)."""
    states = list(GRID) + [s for s in ("flat", "hanging") if s not in GRID]
    return [seed, list(GARMENT_TYPES).index(garment), states.index(state) if state in states else len(states)]


def make_perception(
    onnx: str | Path | None,
    oracle: OracleConfig,
    config: StretchConfig,
    stream: int | Sequence[int],
    categories: Sequence[str],
) -> Perception:
    """The network (``onnx`` path) or the oracle with the random stream ``[*stream, 1]``."""
    if onnx is not None:
        return OnnxPerception(onnx, rotations_deg=config.network_rotations_deg)
    rng = np.random.default_rng([*np.atleast_1d(stream).tolist(), 1])
    return OraclePerception(oracle, config.view_px_per_m, rng, categories)


#: The paper's grid: each initial state with the garments it applies to.
GRID: dict[str, tuple[str, ...]] = {
    "folded_hem": ("tee", "long_sleeve", "tank", "shorts", "trousers", "skirt", "towel"),
    "folded_collar": ("tee", "long_sleeve", "tank", "towel"),
    "folded_sleeves": ("tee", "long_sleeve"),
    "folded_waist": ("shorts", "trousers", "skirt"),
    "folded_legs": ("shorts", "trousers"),
    "crumbled": ("tee", "long_sleeve", "tank", "shorts", "trousers", "skirt", "towel"),
}
FOLDED_STATES: tuple[str, ...] = tuple(s for s in GRID if s.startswith("folded"))


@dataclass(frozen=True)
class RunSpec:
    """One row of the tables: a perception and a policy variant.

    Attributes:
        name: the row's label.
        perception: ``oracle`` or ``network``.
        policy: policy overrides (on top of the loaded config).
        oracle: oracle overrides.
        classification: the row of Table 9 (the category comes from perception, errors included); otherwise the
            category is given (the oracle's without errors, the network's replaced by the garment's,
            :class:`~cml.robot.manipulation.analysis.GivenCategory`).
        flap: how the folded states are folded (:func:`reset_world`).
        states: the states this row runs (default: all of the grid's).
    """

    name: str
    perception: str
    policy: dict[str, Any] = field(default_factory=dict)
    oracle: dict[str, Any] = field(default_factory=dict)
    classification: bool = False
    flap: str = "under"
    states: tuple[str, ...] | None = None


PAPER = {"ordering": "paper", "stretch": "random", "robust_alignment": False}
OURS = {"ordering": "gain", "stretch": "directed", "robust_alignment": True, "skip_failed_placements": True,
        "recentre": True, "recentre_blocked_only": True, "recentre_counts_hidden": True, "sticky_alignment": True,
        "pair_placement": True}


def default_runs(network: bool, classification_error: float = 0.2,
                 network_policy: Mapping[str, Any] | None = None) -> list[RunSpec]:
    """The rows. Oracle perception with the paper's method and with ours on the simulator's named states (flaps
    tucked under), the same two on the folded states with the flap laid over, ours with classification errors
    (flap over, and crumbled), and, with a network, four rows (flap over, and crumbled): each method with the
    category given and with the network's classification, with ``network_policy`` (its certainty limits,
    :mod:`cml.robot.manipulation.calibrate`) on top of each method."""
    folded_over = (*FOLDED_STATES,)
    over_and_crumbled = (*FOLDED_STATES, "crumbled")
    runs = [
        RunSpec("oracle, paper", "oracle", dict(PAPER)),
        RunSpec("oracle, ours", "oracle", dict(OURS)),
        RunSpec("oracle, paper, flap over", "oracle", dict(PAPER), flap="over", states=folded_over),
        RunSpec("oracle, ours, flap over", "oracle", dict(OURS), flap="over", states=folded_over),
        RunSpec(f"oracle, ours, flap over, classification ({classification_error:.0%} errors)", "oracle",
                dict(OURS), {"category_error": classification_error}, classification=True, flap="over",
                states=over_and_crumbled),
    ]  # fmt: skip
    if network:
        limits = dict(network_policy or {})
        for name, method in (("paper", PAPER), ("ours", OURS)):
            runs += [RunSpec(f"network, {name}, flap over, category given", "network", {**method, **limits},
                             flap="over", states=over_and_crumbled),
                     RunSpec(f"network, {name}, flap over", "network", {**method, **limits}, classification=True,
                             flap="over", states=over_and_crumbled)]  # fmt: skip
    return runs


def network_overrides(path: str | Path) -> dict[str, Any]:
    """The ``policy`` overrides of a network config file (validated against :class:`StretchConfig`).

    Raises:
        ValueError: for a file without a ``policy`` mapping or with an unknown key.
    """
    raw = yaml.safe_load(Path(path).read_text()) or {}
    pol = raw.get("policy") if isinstance(raw, dict) else None
    if not isinstance(pol, dict) or set(raw) - {"policy"}:
        raise ValueError(f"{path}: expected a mapping with only 'policy' (the network's policy overrides)")
    load_config(policy=pol)  # validates the keys and values
    return dict(pol)


def run_grid(
    runs: Sequence[RunSpec],
    grid: Mapping[str, Sequence[str]],
    seeds: Sequence[int],
    config: StretchConfig,
    oracle: OracleConfig,
    templates: dict[str, Template],
    onnx: str | Path | None = None,
    spacing_m: float = 0.05,
    progress: bool = True,
    speed_mps: float = EPISODE_SPEED_MPS,
) -> list[dict[str, Any]]:
    """Every run x state x garment x seed; one record per episode (see :class:`EpisodeResult`)."""
    records: list[dict[str, Any]] = []
    garments = sorted({g for gs in grid.values() for g in gs}, key=lambda g: list(GARMENT_TYPES).index(g))
    for garment in garments:
        world = build_world(garment, spacing_m, speed_mps=speed_mps)
        try:
            for state, applies in grid.items():
                if garment not in applies:
                    continue
                for run in runs:
                    if run.states is not None and state not in run.states:
                        continue
                    cfg = replace(config, **run.policy)
                    ora = replace(oracle, **run.oracle)
                    for seed in seeds:
                        t0 = time.perf_counter()
                        reset_world(world, state, seed, run.flap)
                        stream = episode_stream(garment, state, seed)
                        perception = make_perception(onnx if run.perception == "network" else None, ora, cfg, stream,
                                                     sorted(templates))  # fmt: skip
                        if not run.classification and run.perception == "oracle":
                            perception = replace_oracle_categories(perception)
                        elif not run.classification:
                            perception = GivenCategory(perception, category_name(world.garment.category))
                        res = run_episode(world, perception, templates, cfg, np.random.default_rng([*stream, 2]))
                        rec = {"run": run.name, "garment": garment, "state": state, "seed": seed, **res.summary(),
                               "wall_s": time.perf_counter() - t0, "sim_s": world.sim_time_s}  # fmt: skip
                        records.append(rec)
                        if progress:
                            print(f"[{run.name}] {garment} {state} {seed}: {res.outcome} ({res.steps} steps) "
                                  f"true={res.true_success} {rec['wall_s']:.1f}s", flush=True)  # fmt: skip
        finally:
            world.close()
    return records


def replace_oracle_categories(perception: Perception) -> Perception:
    """The oracle without category errors (the category is given)."""
    if isinstance(perception, OraclePerception):
        perception.config = replace(perception.config, category_error=0.0)
    return perception


# ------------------------------------------------------------------------------------------------------- tables
def _rate(flags: Sequence[bool]) -> str:
    n = len(flags)
    if n == 0:
        return MISSING
    k = int(sum(bool(f) for f in flags))
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {100 * k / n:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"


def success_table(records: Sequence[Mapping[str, Any]], run: str) -> str:
    """Table 6: true success per state (columns) and garment (rows) of one run, with 95 % Wilson intervals."""
    recs = [r for r in records if r["run"] == run]
    states = [s for s in GRID if any(r["state"] == s for r in recs)]
    garments = [g for g in GARMENT_TYPES if any(r["garment"] == g for r in recs)]
    rows = []
    for g in garments:
        cells = [_rate([r["true_success"] for r in recs if r["garment"] == g and r["state"] == s])
                 if g in GRID[s] else "" for s in states]  # fmt: skip
        rows.append([g, *cells, _rate([r["true_success"] for r in recs if r["garment"] == g])])
    rows.append(["all", *[_rate([r["true_success"] for r in recs if r["state"] == s]) for s in states],
                 _rate([r["true_success"] for r in recs])])  # fmt: skip
    return markdown_table(["garment", *states, "all states"], rows, title=f"Success per state and garment: {run}")


def failure_table(records: Sequence[Mapping[str, Any]], run: str) -> str:
    """Table 8: per garment, the share of failures that stalled, closeness over stalled runs (mean ± std), bad
    moves and false successes."""
    recs = [r for r in records if r["run"] == run]
    garments = [g for g in GARMENT_TYPES if any(r["garment"] == g for r in recs)]
    rows = []
    for g in [*garments, "all"]:
        rr = [r for r in recs if g in ("all", r["garment"])]
        failed = [r for r in rr if not r["true_success"]]
        stalled = [r for r in failed if r["outcome"] == "stalled"]
        close = np.array([r["closeness_m"] for r in stalled], np.float64) * 100
        closeness = f"{close.mean():.1f} ± {close.std():.1f}" if len(close) else MISSING
        stall_share = _rate([r["outcome"] == "stalled" for r in failed])
        rows.append([g, str(len(rr)), str(len(failed)), stall_share, closeness, _rate([r["bad_move"] for r in rr]),
                     _rate([r["false_success"] for r in rr])])  # fmt: skip
    header = ["garment", "episodes", "failures", "failures that stalled", "closeness cm (stalled)", "bad moves",
              "false successes"]  # fmt: skip
    return markdown_table(header, rows, title=f"Failures: {run}")


def classification_table(records: Sequence[Mapping[str, Any]], run: str) -> str:
    """Table 9: the run with classification: per garment, steps classified right, success, false successes."""
    recs = [r for r in records if r["run"] == run]
    garments = [g for g in GARMENT_TYPES if any(r["garment"] == g for r in recs)]
    rows = []
    for g in [*garments, "all"]:
        rr = [r for r in recs if g in ("all", r["garment"])]
        acc = np.array([r["category_correct"] for r in rr], np.float64) * 100
        rows.append([g, str(len(rr)), f"{np.nanmean(acc):.0f}", _rate([r["true_success"] for r in rr]),
                     _rate([r["false_success"] for r in rr])])  # fmt: skip
    return markdown_table(["garment", "episodes", "steps classified right %", "success", "false successes"], rows,
                          title=f"With classification: {run}")  # fmt: skip


def summary_table(records: Sequence[Mapping[str, Any]], runs: Sequence[str]) -> str:
    """One row per run: success on the folded states, on crumbled, overall; false successes; refusals; steps."""
    rows = []
    for run in runs:
        rr = [r for r in records if r["run"] == run]
        folded = [r["true_success"] for r in rr if r["state"] in FOLDED_STATES]
        crumbled = [r["true_success"] for r in rr if r["state"] == "crumbled"]
        steps = np.array([r["steps"] for r in rr], np.float64)
        rows.append([run, _rate(folded), _rate(crumbled), _rate([r["true_success"] for r in rr]),
                     _rate([r["false_success"] for r in rr]), str(sum(r["outcome"] == "refused" for r in rr)),
                     str(sum(bool(r["refused_moved"]) for r in rr)), f"{np.median(steps):.0f}"])  # fmt: skip
    header = ["run", "success, folded states", "success, crumbled", "success, all", "false successes",
              "refused commands", "refused and executed", "median steps"]  # fmt: skip
    return markdown_table(header, rows, title="Summary (95 % Wilson intervals)")


def placement_table(records: Sequence[Mapping[str, Any]], runs: Sequence[str]) -> str:
    """One row per run: the landmarks its executed placements carried, how many of them were truly in place already
    (the perception called them misplaced) and how many were seen more than the tolerance from where they truly lay
    (the gripper went for the wrong spot). Pooled over episodes, so the intervals treat placements as independent."""
    rows = []
    for run in runs:
        rr = [r for r in records if r["run"] == run]
        placed = sum(int(r["placed"]) for r in rr)
        cells = []
        for key in ("placed_in_place", "placed_misread"):
            k = sum(int(r[key]) for r in rr)
            cells.append(_rate([True] * k + [False] * (placed - k)))
        rows.append([run, str(len(rr)), str(placed), *cells])
    header = ["run", "episodes", "landmarks placed", "already within tolerance", "seen > tolerance from the truth"]
    return markdown_table(header, rows, title="Placements (pooled over episodes)")


def render_tables(records: Sequence[Mapping[str, Any]], runs: Sequence[RunSpec]) -> str:
    names = [r.name for r in runs if any(rec["run"] == r.name for rec in records)]
    parts = [summary_table(records, names), placement_table(records, names)]
    parts += [success_table(records, n) for n in names]
    parts += [failure_table(records, n) for n in names]
    parts += [classification_table(records, r.name) for r in runs if r.classification and r.name in names]
    return "\n".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="cml-eval-manipulation", description=__doc__)
    p.add_argument("--out", type=Path, default=Path("outputs/eval_manipulation"))
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--states", nargs="+", default=list(GRID), choices=list(GRID))
    p.add_argument("--garments", nargs="+", default=list(GARMENT_TYPES), choices=list(GARMENT_TYPES))
    p.add_argument("--onnx", type=Path, default=None, help="trained network: adds its rows")
    p.add_argument("--runs", nargs="+", default=None, help="row names to run (default: all)")
    p.add_argument("--classification-error", type=float, default=0.2)
    p.add_argument("--config", type=Path, default=None)
    p.add_argument("--network-config", type=Path, default=None,
                   help="YAML {policy: {...}} for the network's rows only: its certainty limits "
                        "(python -m cml.robot.manipulation.calibrate writes one)")
    p.add_argument("--spacing", type=float, default=0.05, help="garment mesh spacing, metres")
    p.add_argument("--speed", type=speed_arg, default=EPISODE_SPEED_MPS, help="gripper speed of the carries, m/s")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)

    def body() -> int:
        t0 = time.perf_counter()
        config, oracle = load_config(args.config)
        templates = load_templates()
        network_policy = None
        if args.network_config is not None:
            network_policy = network_overrides(args.network_config)
        runs = default_runs(args.onnx is not None, args.classification_error, network_policy)
        if args.runs:
            runs = [r for r in runs if r.name in args.runs]
        grid = {s: tuple(g for g in GRID[s] if g in args.garments) for s in args.states}
        records = run_grid(runs, grid, args.seeds, config, oracle, templates, args.onnx, args.spacing,
                           progress=not args.quiet, speed_mps=args.speed)  # fmt: skip
        wall = time.perf_counter() - t0
        args.out.mkdir(parents=True, exist_ok=True)
        with (args.out / "episodes.jsonl").open("w") as f:
            for r in records:
                f.write(json.dumps(r) + "\n")
        text = render_tables(records, runs)
        text += (f"\n{len(records)} episodes, seeds {args.seeds}, mesh spacing {args.spacing} m, "
                 f"carries at {args.speed} m/s, "
                 f"wall time {wall:.0f} s ({wall / max(len(records), 1):.1f} s per episode)\n")  # fmt: skip
        (args.out / "tables.md").write_text(text)
        print(text)
        return 0

    return run_cli("cml-eval-manipulation", body)


if __name__ == "__main__":
    sys.exit(main())
