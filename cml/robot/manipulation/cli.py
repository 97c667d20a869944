"""``cml-manipulate`` (run stretching episodes in the garment world and write their logs and GIFs) and
``cml-make-template`` (write a category template from an observation of a flat garment)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cml.errors import run_cli
from cml.robot.manipulation.analysis import GivenCategory, analyse
from cml.robot.manipulation.config import OracleConfig, StretchConfig, load_config
from cml.robot.manipulation.episode import EpisodeResult, run_episode
from cml.robot.manipulation.evaluate import (
    EPISODE_SPEED_MPS,
    FLAPS,
    build_world,
    episode_stream,
    make_perception,
    reset_world,
    speed_arg,
)
from cml.robot.manipulation.oracle import OraclePerception, category_name
from cml.robot.manipulation.templates import Template, load_templates, template_from_landmarks, write_template


def manipulate(
    garment: str,
    state: str,
    seeds: Sequence[int],
    out_dir: Path,
    config: StretchConfig,
    oracle: OracleConfig,
    templates: dict[str, Template],
    onnx: str | Path | None = None,
    spacing_m: float = 0.05,
    flap: str = "under",
    speed_mps: float = EPISODE_SPEED_MPS,
    category_given: bool = False,
) -> list[EpisodeResult]:
    """Run one episode per seed of ``garment`` from ``state``; each writes ``out_dir/<garment>_<state>_<seed>``.
    With ``category_given`` the perception's category is replaced by the garment's (:class:`GivenCategory`)."""
    results = []
    world = build_world(garment, spacing_m, speed_mps=speed_mps)
    try:
        for seed in seeds:
            reset_world(world, state, seed, flap)
            stream = episode_stream(garment, state, seed)  # the same streams as the grid's episode
            perception = make_perception(onnx, oracle, config, stream, sorted(templates))
            if category_given:
                perception = GivenCategory(perception, category_name(world.garment.category))
            res = run_episode(world, perception, templates, config, np.random.default_rng([*stream, 2]),
                              out_dir=out_dir / f"{garment}_{state}_{seed}")  # fmt: skip
            results.append(res)
            print(f"{garment} {state} seed {seed}: {res.outcome} after {res.steps} steps, true success "
                  f"{res.true_success}, final error {res.final_true_m:.3f} m ({res.reason})")  # fmt: skip
    finally:
        world.close()
    return results


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None, help="policy/oracle YAML (default: the shipped one)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="policy overrides, e.g. ordering=gain stretch=directed; oracle.KEY=VALUE for the oracle")
    p.add_argument("--spacing", type=float, default=0.05, help="garment mesh spacing, metres")


def parse_overrides(items: Sequence[str]) -> tuple[dict[str, object], dict[str, object]]:
    """``KEY=VALUE`` strings (YAML values) -> (policy overrides, oracle overrides)."""
    import yaml

    pol: dict[str, object] = {}
    ora: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"override {item!r} must be KEY=VALUE")
        target, key = (ora, key[len("oracle."):]) if key.startswith("oracle.") else (pol, key)
        target[key] = yaml.safe_load(value)
    return pol, ora


def manipulate_main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="cml-manipulate", description=__doc__)
    p.add_argument("--garment", default="tee")
    p.add_argument("--state", default="folded_hem")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--out", type=Path, default=Path("outputs/manipulate"))
    p.add_argument("--flap", default="under", choices=FLAPS, help="folded states: flap tucked under or laid over")
    p.add_argument("--onnx", type=Path, default=None, help="perception network (default: oracle perception)")
    p.add_argument("--templates", type=Path, default=None, help="template folder (default: the shipped ones)")
    p.add_argument("--speed", type=speed_arg, default=EPISODE_SPEED_MPS, help="gripper speed of the carries, m/s")
    p.add_argument("--category-given", action="store_true",
                   help="the garment's category is given: perception's classification is not used")
    _common(p)
    args = p.parse_args(argv)

    def body() -> int:
        pol, ora = parse_overrides(args.set)
        config, oracle = load_config(args.config, pol, ora)
        templates = load_templates(args.templates)
        results = manipulate(args.garment, args.state, args.seeds, args.out, config, oracle, templates, args.onnx,
                             args.spacing, args.flap, args.speed, args.category_given)  # fmt: skip
        (args.out / "summary.json").write_text(json.dumps([r.summary() for r in results], indent=1))
        return 0

    return run_cli("cml-manipulate", body)


def make_template(garment: str, config: StretchConfig, spacing_m: float = 0.05) -> Template:
    """The template of ``garment`` from a top view of it lying flat (oracle perception without noise, landmarks
    mapped onto the table plane by the analysis step)."""
    world = build_world(garment, spacing_m)
    try:
        world.reset("flat", seed=0)
        obs = world.observe(config.camera)
        perception = OraclePerception(OracleConfig(), config.view_px_per_m, np.random.default_rng(0))
        analysis = analyse(obs, perception, config)
        name = category_name(world.garment.category)
        source = {"made_by": "cml-make-template", "garment": garment, "spacing_m": spacing_m,
                  "camera": config.camera, "state": "flat"}  # fmt: skip
        return template_from_landmarks(name, garment, analysis.landmarks_xy_m, world.garment.has_landmark, source)
    finally:
        world.close()


def make_template_main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="cml-make-template", description=make_template.__doc__)
    p.add_argument("garments", nargs="+", help="garment types (tee, long_sleeve, tank, shorts, trousers, skirt, towel)")
    p.add_argument("--out", type=Path, required=True, help="folder for <garment>.yaml")
    _common(p)
    args = p.parse_args(argv)

    def body() -> int:
        pol, ora = parse_overrides(args.set)
        config, _ = load_config(args.config, pol, ora)
        for g in args.garments:
            path = write_template(make_template(g, config, args.spacing), args.out / f"{g}.yaml")
            print(f"wrote {path}")
        return 0

    return run_cli("cml-make-template", body)


if __name__ == "__main__":
    sys.exit(manipulate_main())
