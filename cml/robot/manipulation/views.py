"""``cml-synth-views``: training images of what the stretching policy's network is shown.

The policy does not run the network on a camera frame but on the garment's region of the virtual top-down view
(:func:`cml.robot.manipulation.analysis.garment_region`): the episodes' top camera warped to the view, the garment
segmented from the table and boxed. The other synthetic sets (``cml-synth``) are camera frames of other scenes; this
one renders the episodes' own world (:func:`~cml.robot.manipulation.evaluate.build_world`) in the states an episode
passes through and writes the view, so a network trained on it sees the robot's input:

* a garment of any type, in a state of the grid (folded with the flap tucked under or laid over, crumbled) or flat,
  staged by :func:`~cml.robot.manipulation.evaluate.reset_world` with a seed of its own (at least
  :data:`MIN_WORLD_SEED`, far from the grid's and the calibration's seeds);
* then 0-3 random pick-and-place pulls of the top layer (the states between an episode's steps);
* half the samples in the episodes' look (the world's default cloth and table), half with a random one
  (:func:`~cml.robot.sim.scene.sample_appearance`); the top camera moved by up to 3 cm and 2 degrees, its
  calibration (and so the warp) following it;
* the view image as PNG (the policy sees it uncompressed), the box :func:`garment_region` computes, the landmarks
  warped into the view (hidden ones marked so, as ``cml-synth`` does).

The layout is ``cml-synth``'s (``info.csv`` in the In-Lab columns, ``images/``, ``gt/<stem>.json``,
``manifest.json``), read by ``cml-train`` / ``cml-eval`` as any other synthetic set; every sample is a pure function
of ``(seed, index)`` and a rerun completes a folder. A sample whose random look cannot be segmented from its table
(:data:`MIN_SEGMENT_IOU`) is rendered again in the default look, and says so in its record.

``cml-synth-views out/ --count 2000 --seed 500``
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from cml.errors import run_cli
from cml.robot.geometry import apply_homography
from cml.robot.interface import WorkspaceError
from cml.robot.manipulation.analysis import garment_region
from cml.robot.manipulation.config import StretchConfig, load_config
from cml.robot.manipulation.evaluate import FLAPS, GRID, TOP_CAMERA, build_world, reset_world
from cml.robot.sim.garments import GARMENT_TYPES
from cml.robot.sim.scene import Appearance, sample_appearance
from cml.robot.sim.synth import SPLITS, atomic_image, atomic_json, check_settings, sample_rng, stem, write_index
from cml.robot.sim.world import GarmentWorld

#: 1.0: first version. 1.1: a landmark is in the picture within ``[0, size - 1]``, as the readers check (1.0 counted
#: up to ``size``: 4 of 1,600 samples had a landmark the reader clipped).
VIEWS_VERSION = "1.1"
#: Staging seeds are drawn from ``[MIN_WORLD_SEED, 2**31)``: the reported grid uses 0-4, calibration 100-104.
MIN_WORLD_SEED = 10_000
#: Camera jitter: up to this many metres in position and look-at point, and 2 degrees of field of view.
CAMERA_JITTER_M = 0.03
#: The policy's segmentation of a sample must overlap the garment's true pixels in the view by at least this IoU,
#: else the sample is redrawn in the default look (a random table close to the cloth's colour, or patterned,
#: defeats the colour segmentation, and the box would not be the garment's).
MIN_SEGMENT_IOU = 0.8


@dataclass(frozen=True)
class ViewsConfig:
    """What to render: ``count`` samples of ``seed`` into ``out_dir`` for ``garments``; ``random_look`` is the
    share of samples in a random appearance; ``max_pulls`` the most random pulls before the picture."""

    out_dir: str
    count: int = 100
    seed: int = 0
    garments: tuple[str, ...] = GARMENT_TYPES
    random_look: float = 0.5
    max_pulls: int = 3

    def validate(self) -> None:
        """Raise ``ValueError`` naming the bad field."""
        if self.count < 0:
            raise ValueError(f"count must be >= 0, got {self.count}")
        bad = [g for g in self.garments if g not in GARMENT_TYPES]
        if bad or not self.garments:
            raise ValueError(f"garments must be a non-empty subset of {GARMENT_TYPES}, got {self.garments}")
        if not 0.0 <= self.random_look <= 1.0:
            raise ValueError(f"random_look must be in [0, 1], got {self.random_look}")
        if self.max_pulls < 0:
            raise ValueError(f"max_pulls must be >= 0, got {self.max_pulls}")


def states_of(garment: str) -> tuple[str, ...]:
    """The grid's states that apply to ``garment``, and ``flat``."""
    return (*(s for s, gs in GRID.items() if garment in gs), "flat")


def _look(rng: np.random.Generator, random_look: bool) -> Appearance:
    jitter = {TOP_CAMERA.name: (*rng.uniform(-CAMERA_JITTER_M, CAMERA_JITTER_M, 5), float(rng.uniform(-2, 2)))}
    if random_look:
        return replace(sample_appearance(rng, (TOP_CAMERA,)), camera_jitter=jitter)
    return Appearance(camera_jitter=jitter)


def _random_pull(world: GarmentWorld, rng: np.random.Generator) -> bool:
    """Pick the top layer at a random vertex and lay it 5-25 cm away in a random direction; False when refused."""
    v = world.vertices()
    pick = v[int(rng.integers(len(v)))].copy()
    angle = rng.uniform(0, 2 * np.pi)
    place = pick + float(rng.uniform(0.05, 0.25)) * np.array([np.cos(angle), np.sin(angle), 0.0])
    try:
        world.pick_place(pick, place, lift_m=float(rng.uniform(0.03, 0.1)), arc=bool(rng.random() < 0.5))
    except WorkspaceError:  # GraspError too: no cloth under the point
        return False
    return True


def render_view(cfg: ViewsConfig, index: int, policy: StretchConfig) -> dict[str, object]:
    """Stage, render and write sample ``index``; return its ground-truth record (also written as JSON)."""
    rng = sample_rng(cfg.seed, index)
    garment = cfg.garments[int(rng.integers(len(cfg.garments)))]
    choices = states_of(garment)
    state = choices[int(rng.integers(len(choices)))]
    flap = FLAPS[int(rng.integers(len(FLAPS)))] if state.startswith("folded") else "under"
    world_seed = int(rng.integers(MIN_WORLD_SEED, 2**31))
    pulls = int(rng.integers(cfg.max_pulls + 1))
    random_look = bool(rng.random() < cfg.random_look)
    look_seed = int(rng.integers(2**31))
    for attempt_random in ([True, False] if random_look else [False]):
        world = build_world(garment, appearance=_look(np.random.default_rng(look_seed), attempt_random))
        try:
            reset_world(world, state, world_seed, flap)
            done = sum(_random_pull(world, np.random.default_rng([world_seed, 1, k])) for k in range(pulls))
            obs = world.observe(TOP_CAMERA.name)
            garment_obj = world.garment
        finally:
            world.close()
        region = garment_region(obs, policy)
        assert obs.mask is not None
        truth = cv2.warpPerspective(obs.mask.astype(np.uint8), region.camera_to_view, region.view.size_px,
                                    flags=cv2.INTER_NEAREST) > 0  # fmt: skip
        iou = float((truth & region.mask).sum()) / max(int((truth | region.mask).sum()), 1)
        if len(region.contour_px) and iou >= MIN_SEGMENT_IOU:
            break
    assert obs.landmarks_px is not None and obs.landmarks_visible is not None and obs.landmarks_xyz is not None
    w, h = region.view.size_px
    lm = apply_homography(region.camera_to_view, obs.landmarks_px.astype(np.float64))
    has = np.asarray(garment_obj.has_landmark, bool)
    in_pic = has & np.all((lm >= 0) & (lm <= [w - 1, h - 1]), axis=1)
    vis = in_pic & (np.asarray(obs.landmarks_visible) > 0)
    out = Path(cfg.out_dir)
    for sub in ("images", "gt"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    name = f"{stem(index)}.png"
    atomic_image(out / "images" / name, region.view_rgb[..., ::-1], [])
    record: dict[str, object] = {
        "index": index,
        "image_name": name,
        "split": SPLITS[index % len(SPLITS)],
        "garment": garment,
        "category": garment_obj.category,
        "category_type": garment_obj.category_type,
        "state": state if flap == "under" else f"{state} (flap over)",
        "world_seed": world_seed,
        "pulls": pulls,
        "pulls_done": int(done),
        "look": "random" if attempt_random else ("default (random look not segmentable)" if random_look else "default"),
        "segment_iou": iou,
        "bbox": [float(b) for b in region.bbox_px],
        "landmarks_px": np.where(has[:, None], lm, 0.0).tolist(),
        "landmarks_visible": vis.astype(int).tolist(),
        "landmarks_in_picture": in_pic.astype(int).tolist(),
        "landmarks_xyz": [None if np.isnan(p[0]) else p.tolist() for p in obs.landmarks_xyz],
        "camera_to_view": region.camera_to_view.tolist(),
    }
    atomic_json(out / "gt" / f"{stem(index)}.json", record)
    return record


def generate(cfg: ViewsConfig, policy: StretchConfig | None = None) -> dict[str, object]:
    """Render (or complete) the set; return the manifest.

    Raises:
        ValueError: for a bad configuration or a folder made with other settings.
    """
    cfg.validate()
    policy = policy or load_config()[0]
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    settings = {
        "seed": cfg.seed, "garments": list(cfg.garments), "random_look": cfg.random_look,
        "max_pulls": cfg.max_pulls, "generator_version": VIEWS_VERSION, "view_size_px": policy.view_size_px,
        "view_px_per_m": policy.view_px_per_m, "segment_threshold": policy.segment_threshold,
    }  # fmt: skip
    check_settings(out, settings)
    todo = [i for i in range(cfg.count) if not (out / "gt" / f"{stem(i)}.json").is_file()]
    for i in todo:
        render_view(cfg, i, policy)
    header = {"generator": "cml-synth-views", "mode": "robot_view", **settings}
    return write_index(out, cfg.count, header, len(todo), ("garment", "state", "look", "split"))


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``cml-synth-views``."""
    ap = argparse.ArgumentParser(prog="cml-synth-views", description=__doc__.split("\n\n")[0])
    ap.add_argument("out_dir", help="output folder (completed when it exists)")
    ap.add_argument("--count", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--garments", nargs="+", choices=GARMENT_TYPES, default=list(GARMENT_TYPES))
    ap.add_argument("--random-look", type=float, default=0.5, help="share of samples in a random appearance")
    ap.add_argument("--max-pulls", type=int, default=3, help="most random pulls before the picture")
    args = ap.parse_args(argv)
    cfg = ViewsConfig(args.out_dir, args.count, args.seed, tuple(args.garments), args.random_look, args.max_pulls)

    def body() -> int:
        try:
            cfg.validate()
        except ValueError as e:
            ap.error(str(e))
        manifest = generate(cfg)
        print(json.dumps(manifest["counts"], indent=1))
        print(f"wrote {cfg.count} samples to {cfg.out_dir}")
        return 0

    return run_cli("cml-synth-views", body)


if __name__ == "__main__":
    sys.exit(main())
