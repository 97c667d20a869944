"""``cml-synth``: write a synthetic garment dataset in the In-Lab CSV format.

Layout of the output folder (read it with ``cml.data.inlab.read_inlab(out/"info.csv", left_right="image")``)::

    info.csv            In-Lab columns: image_name, bbox, split, category, 8 landmarks (x, y, vis, in_pic), attrs
    images/<stem>.jpg   RGB (or .png)
    depth/<stem>.png    uint16 millimetres along the optical axis, 0 = invalid
    masks/<stem>.png    uint8 garment mask (255 = cloth)
    gt/<stem>.json      full ground truth of the sample (all landmark pixels, occluded ones too, world points,
                        state, folds, garment parameters); also the resume marker
    manifest.json       seed, generator version, mode, counts, ``"left_right": "image"``

Landmarks follow our (DeepFashion) convention: ``left`` is on the image's left for the garment lying front-up
in the canonical top view. In the CSV a landmark that is absent or hidden has ``x = y = 0`` and ``vis = 0``.

Every sample is a pure function of ``(seed, index)``: samples are generated in parallel by a process pool in any
order, and a rerun skips samples whose ``gt/<stem>.json`` exists, then rewrites ``info.csv`` atomically.

Modes:
* ``geometric``: analytic folds of the flat mesh (the named folded states with jittered lines, or 1-3 random
  folds), no physics; random in-plane pose.
* ``physical``: the garment is picked at random points, lifted, dropped and settled (1-2 drops) in MuJoCo, or
  (:data:`HANGING_FRACTION` of the samples) hangs from the two grippers as in the In-Lab scene, seen by the
  ``front`` camera.
* ``realistic``: the real robot scenes. Garments are sewn (front and back panels joined at the seams,
  :func:`~cml.robot.sim.garments.two_layer`) from procedural cloth (jersey, denim, knit, stripes, prints,
  :mod:`~cml.robot.sim.materials`). :data:`LAB_FRACTION` of the samples are the In-Lab scene: the garment, held at
  its shoulders or waist corners by two drawn robot arms, drapes under gravity in MuJoCo in front of a wall, above
  a wooden table, seen by a front camera framed around it; the rest are the CTU scene: the garment flat, wrinkled
  or folded on wooden boards, seen from above. Frames get camera noise, blur and JPEG compression.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from cml.data import inlab
from cml.robot.interface import Observation
from cml.robot.sim.garments import (
    CATEGORY_TYPE_UPPER,
    DEFAULT_PARAMS,
    GARMENT_TYPES,
    Garment,
    GarmentParams,
    make_garment,
    two_layer,
)
from cml.robot.sim.materials import camera_effects, sample_cloth
from cml.robot.sim.scene import DEFAULT_CAMERAS, Appearance, CameraSpec, PhysicsConfig, sample_appearance
from cml.robot.sim.states import GEOMETRIC_STATES, apply_folds, jitter_fold, random_folds, state_folds

#: 1.1: chest graphics on plain tops. 1.2: the realistic CTU scene's top camera keeps the garment's orientation
#: (turned by up to ±0.8 rad as documented; 1.1 turned it uniformly, from the camera's tilt: ``CameraSpec.xyaxes``).
#: 1.3: realistic tops have their back neckline cut higher than the front one (:data:`BACK_NECK_DEPTH`), so the
#: front neckline shows the inside of the back panel, as on a sewn top, instead of the wall or table behind; drawn
#: from a stream of its own (:func:`_cut_rng`), so a 1.3 sample differs from the 1.2 one of the same seed and index
#: only in its back neckline (and in how the cloth drapes with it).
GENERATOR_VERSION = "1.3"
MODES = ("geometric", "physical", "realistic")
CAMERAS = ("top", "oblique")
SPLITS = ("train",) * 8 + ("val", "test")
#: Share of ``physical`` samples that hang from the two grippers (the In-Lab scene, seen by the ``front`` camera).
HANGING_FRACTION = 0.3
#: Share of ``realistic`` samples in the In-Lab scene (the rest are the CTU scene).
LAB_FRACTION = 0.6
#: Range of a realistic top's back neckline depth as a share of its front one's (drawn per sample): a tee's back
#: neck drops a few centimetres where its front drops about ten, a scooped or V back cuts deeper.
BACK_NECK_DEPTH = (0.15, 0.5)
#: Mesh spacing per mode when none is given: the realistic garments have two panels that collide with each other
#: while they drape, so they get a coarser mesh.
DEFAULT_SPACING_M = {"geometric": 0.035, "physical": 0.035, "realistic": 0.045}
#: Cloth of the realistic mode: softer than the default sheet (young 5e6 instead of 5e7), so sleeves and legs fall.
REALISTIC_PHYSICS = PhysicsConfig(young=5e6)

@dataclass(frozen=True)
class SynthConfig:
    """What to generate.

    Attributes:
        out_dir: output folder (created).
        count: number of samples (indices ``0 .. count - 1``).
        seed: global seed.
        mode: ``geometric`` or ``physical``.
        workers: processes (1 = in this process).
        width_px: image width.
        height_px: image height.
        garments: garment types to draw from (uniformly).
        cameras: camera names to draw from (uniformly).
        spacing_m: mesh spacing (``None``: :data:`DEFAULT_SPACING_M` of the mode).
        image_format: ``jpg`` or ``png``.
    """

    out_dir: str
    count: int = 100
    seed: int = 0
    mode: str = "geometric"
    workers: int = 1
    width_px: int = 640
    height_px: int = 480
    garments: tuple[str, ...] = GARMENT_TYPES
    cameras: tuple[str, ...] = CAMERAS
    spacing_m: float | None = None
    image_format: str = "jpg"

    @property
    def spacing(self) -> float:
        """The mesh spacing this configuration uses, metres."""
        return DEFAULT_SPACING_M[self.mode] if self.spacing_m is None else float(self.spacing_m)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the bad field."""
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.count < 0 or self.workers < 1:
            raise ValueError(f"count must be >= 0 and workers >= 1, got count={self.count} workers={self.workers}")
        bad = [g for g in self.garments if g not in GARMENT_TYPES]
        if bad or not self.garments:
            raise ValueError(f"garments must be a non-empty subset of {GARMENT_TYPES}, got {self.garments}")
        known = {c.name for c in DEFAULT_CAMERAS}
        if not self.cameras or any(c not in known for c in self.cameras):
            raise ValueError(f"cameras must be a non-empty subset of {sorted(known)}, got {self.cameras}")
        if self.image_format not in ("jpg", "png"):
            raise ValueError(f"image_format must be jpg or png, got {self.image_format!r}")
        if not self.spacing > 0:
            raise ValueError(f"spacing_m must be > 0, got {self.spacing_m}")
        if self.width_px < 16 or self.height_px < 16:
            raise ValueError(f"image size {self.width_px}x{self.height_px} too small")


def sample_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of sample ``index``: a pure function of ``(seed, index)``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 0x5EED]))


def _cut_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of the garment's cut in sample ``index`` (the back neckline), apart from :func:`sample_rng`."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 0xC07]))


def stem(index: int) -> str:
    return f"{index:06d}"


def _rotate(vertices: np.ndarray, angle_rad: float, shift_xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    out = vertices.copy()
    out[:, 0] = c * vertices[:, 0] - s * vertices[:, 1] + shift_xy[0]
    out[:, 1] = s * vertices[:, 0] + c * vertices[:, 1] + shift_xy[1]
    return out


def _garment_size(kind: str, rng: np.random.Generator) -> GarmentParams:
    params = DEFAULT_PARAMS[kind].scaled(float(rng.uniform(0.85, 1.15)), float(rng.uniform(0.9, 1.1)))
    if params.sleeve_length_m > 0 and kind in ("tee", "long_sleeve"):
        params = replace(params, sleeve_length_m=params.sleeve_length_m * float(rng.uniform(0.8, 1.2)))
    return params


def _wrinkled(vertices: np.ndarray, rng: np.random.Generator, amplitude_m: float) -> np.ndarray:
    """``vertices`` lifted by a smooth random field of up to ``amplitude_m`` (wrinkles of a garment spread by hand)."""
    v = vertices.copy()
    lift = np.zeros(len(v))
    for _ in range(4):
        k = rng.uniform(8.0, 25.0)
        d = rng.normal(size=2)
        d /= np.linalg.norm(d)
        lift += np.sin(k * (v[:, :2] @ d) + rng.uniform(0, 2 * np.pi)) * rng.uniform(0.3, 1.0)
    v[:, 2] += amplitude_m * (lift - lift.min()) / max(float(np.ptp(lift)), 1e-9)
    return v


def _framing(rng: np.random.Generator, name: str, target_m: np.ndarray, extent_m: float, width_px: int,
             height_px: int, front: bool) -> CameraSpec:  # fmt: skip
    """A camera whose view holds a garment of ``extent_m`` around ``target_m`` at a random fill of the image height
    (the In-Lab front camera: 38-60 %; the CTU top camera: 55-85 %), slightly off-centre and tilted."""
    fovy = float(rng.uniform(40.0, 52.0))
    fill = rng.uniform(0.38, 0.6) if front else rng.uniform(0.55, 0.85)
    dist = extent_m / (2.0 * fill * np.tan(np.deg2rad(fovy) / 2))
    look = target_m + np.array([*rng.uniform(-0.06, 0.06, 2), 0.0]) * extent_m
    if front:
        pos = look + np.array([rng.uniform(-0.1, 0.1) * dist, -dist, rng.uniform(0.0, 0.2) * dist])
    else:
        pos = look + np.array([*rng.uniform(-0.08, 0.08, 2) * dist, dist])
    return CameraSpec(name, tuple(float(x) for x in pos), tuple(float(x) for x in look), fovy, width_px, height_px)  # type: ignore[arg-type]


def _realistic_scene(
    cfg: SynthConfig, garment: Garment, rng: np.random.Generator
) -> tuple[str, str, Appearance, CameraSpec, list[dict[str, object]] | None, np.ndarray | None]:
    """Draw the scene of a realistic sample: ``(state, camera name, appearance, camera, folds, vertices)``; the
    vertices are ``None`` for the lab scene (physics places the cloth)."""
    lab = rng.random() < LAB_FRACTION
    cloth = sample_cloth(rng, upper=garment.category_type == CATEGORY_TYPE_UPPER)
    scene_seed = int(rng.integers(2**31))
    extent = float(np.ptp(garment.vertices[:, :2], axis=0).max())
    if lab:
        length = float(np.ptp(garment.vertices[:, 1]))
        held_z = max(0.75, length + 0.12)
        camera = _framing(rng, "front", np.array([0.0, 0.0, held_z - 0.45 * length]), max(length, 0.7 * extent),
                          cfg.width_px, cfg.height_px, front=True)  # fmt: skip
        light = (float(rng.uniform(-0.4, 0.4)), float(rng.uniform(0.3, 0.9)), -1.0)
        app = Appearance(cloth=cloth, scene="lab", scene_seed=scene_seed, light_dir=light,
                         light_diffuse=float(rng.uniform(0.45, 0.75)),
                         ambient=float(rng.uniform(0.3, 0.5)))  # fmt: skip
        return "hanging", "front", app, camera, None, None
    choices = (*GEOMETRIC_STATES, "random_folds")
    state = choices[int(rng.integers(len(choices)))]
    if state == "random_folds":
        folds = random_folds(garment, rng, int(rng.integers(1, 3)))
    else:
        folds = [jitter_fold(f, rng) for f in state_folds(garment, state)]
    v = apply_folds(garment.vertices, folds)
    v = _rotate(v, float(rng.uniform(-0.8, 0.8)), np.zeros(2))
    v = _wrinkled(v, rng, float(rng.uniform(0.0, 0.025)))
    v[:, 2] += REALISTIC_PHYSICS.radius_m + 1e-4 - v[:, 2].min()
    centre = 0.5 * (v[:, :2].min(0) + v[:, :2].max(0))
    camera = _framing(rng, "top", np.array([centre[0], centre[1], 0.0]), float(np.ptp(v[:, :2], axis=0).max()),
                      cfg.width_px, cfg.height_px, front=False)  # fmt: skip
    tilt = rng.uniform(-0.5, 0.5, 2)
    app = Appearance(cloth=cloth, scene="floor", scene_seed=scene_seed,
                     light_dir=(float(tilt[0]), float(tilt[1]), -1.0), light_diffuse=float(rng.uniform(0.4, 0.7)),
                     ambient=float(rng.uniform(0.3, 0.5)))  # fmt: skip
    return state, "top", app, camera, [asdict(f) for f in folds], v


def make_sample(cfg: SynthConfig, index: int) -> dict[str, object]:
    """Generate, render and write sample ``index``; return its ground-truth record (also written as JSON)."""
    from cml.robot.sim.world import GarmentWorld

    rng = sample_rng(cfg.seed, index)
    kind = cfg.garments[int(rng.integers(len(cfg.garments)))]
    params = _garment_size(kind, rng)
    garment = make_garment(kind, params, cfg.spacing)
    if cfg.mode == "realistic":
        # From a stream of its own, so that everything else about the sample is what generator 1.2 drew.
        back_neck = float(_cut_rng(cfg.seed, index).uniform(*BACK_NECK_DEPTH))
        return _make_realistic(cfg, index, rng, two_layer(garment, back_neck_depth=back_neck), back_neck)
    appearance = sample_appearance(rng)
    cam_name = cfg.cameras[int(rng.integers(len(cfg.cameras)))]
    hanging = cfg.mode == "physical" and rng.random() < HANGING_FRACTION
    if hanging:
        cam_name = "front"
    spec = next(c for c in DEFAULT_CAMERAS if c.name == cam_name).with_size(cfg.width_px, cfg.height_px)
    world = GarmentWorld(garment, appearance=appearance, cameras=(spec,))
    folds_rec: list[dict[str, object]] = []
    try:
        if cfg.mode == "geometric":
            choices = (*GEOMETRIC_STATES, "random_folds")
            state = choices[int(rng.integers(len(choices)))]
            if state == "random_folds":
                folds = random_folds(garment, rng, int(rng.integers(1, 4)))
            else:
                folds = [jitter_fold(f, rng) for f in state_folds(garment, state)]
            folds_rec = [asdict(f) for f in folds]
            v = apply_folds(garment.vertices, folds)
            v = _rotate(v, float(rng.uniform(-0.5, 0.5)), rng.uniform(-0.05, 0.05, size=2))
            v[:, 2] += world.physics.radius_m + 1e-4
            world.set_vertices(v)
        else:
            state = "hanging" if hanging else "crumbled"
            if hanging:
                world.hang()
            else:
                world.crumple(rng, drops=int(rng.integers(1, 3)))
        obs = world.observe(cam_name)
        vertices_hash = _hash(world.vertices())
    finally:
        world.close()
    return _write_sample(cfg, index, obs, garment, state=state, folds=folds_rec, camera=cam_name,
                         vertices_hash=vertices_hash, garment_pattern=appearance.garment_pattern,
                         table_pattern=appearance.table_pattern, rgb=obs.rgb, jpeg_quality=95)  # fmt: skip


def _make_realistic(
    cfg: SynthConfig, index: int, rng: np.random.Generator, garment: Garment, back_neck_depth: float
) -> dict[str, object]:
    from cml.robot.sim.world import GarmentWorld

    state, cam_name, appearance, camera, folds_rec, vertices = _realistic_scene(cfg, garment, rng)
    world = GarmentWorld(garment, physics=REALISTIC_PHYSICS, appearance=appearance, cameras=(camera,))
    try:
        if vertices is None:
            world.hang(settle_s=1.2, rng=rng, ruffle_m=0.012)
        else:
            world.set_vertices(vertices)
        obs = world.observe(cam_name)
        vertices_hash = _hash(world.vertices())
    finally:
        world.close()
    rgb, quality = camera_effects(obs.rgb, rng)
    assert appearance.cloth is not None
    return _write_sample(cfg, index, obs, garment, state=state, folds=folds_rec or [], camera=cam_name,
                         vertices_hash=vertices_hash, garment_pattern=f"cloth:{appearance.cloth.kind}",
                         table_pattern=f"scene:{appearance.scene}", rgb=rgb, jpeg_quality=quality,
                         extra={"back_neck_depth": back_neck_depth})  # fmt: skip


def _write_sample(
    cfg: SynthConfig,
    index: int,
    obs: Observation,
    garment: Garment,
    *,
    state: str,
    folds: list[dict[str, object]],
    camera: str,
    vertices_hash: str,
    garment_pattern: str,
    table_pattern: str,
    rgb: np.ndarray,
    jpeg_quality: int,
    extra: dict[str, object] | None = None,
) -> dict[str, object]:
    """Write a rendered sample's image (``rgb``, which may differ from ``obs.rgb`` by camera effects), depth, mask
    and ground truth (with the mode's own fields ``extra``); return its record."""
    import cv2

    out = Path(cfg.out_dir)
    assert obs.mask is not None and obs.landmarks_px is not None
    assert obs.landmarks_visible is not None and obs.landmarks_in_picture is not None
    ys, xs = np.nonzero(obs.mask)
    if xs.size:
        bbox = [float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)]
    else:
        bbox = [0.0, 0.0, float(cfg.width_px), float(cfg.height_px)]
    name = f"{stem(index)}.{cfg.image_format}"
    for sub in ("images", "depth", "masks", "gt"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    rgb_path = out / "images" / name
    params_jpg = [int(cv2.IMWRITE_JPEG_QUALITY), int(jpeg_quality)] if cfg.image_format == "jpg" else []
    atomic_image(rgb_path, rgb[..., ::-1], params_jpg)
    depth_mm = np.clip(np.round(obs.depth * 1000.0), 0, 65535).astype(np.uint16)
    atomic_image(out / "depth" / f"{stem(index)}.png", depth_mm, [])
    atomic_image(out / "masks" / f"{stem(index)}.png", obs.mask.astype(np.uint8) * 255, [])
    record: dict[str, object] = {
        "index": index,
        "image_name": name,
        "split": SPLITS[index % len(SPLITS)],
        "garment": garment.kind,
        "params": asdict(garment.params),
        "category": garment.category,
        "category_type": garment.category_type,
        "state": state,
        "folds": folds,
        "camera": camera,
        "intrinsics": obs.intrinsics.tolist(),
        "extrinsics": obs.extrinsics.tolist(),
        "bbox": bbox,
        "landmarks_px": obs.landmarks_px.astype(float).tolist(),
        "landmarks_visible": obs.landmarks_visible.astype(int).tolist(),
        "landmarks_in_picture": obs.landmarks_in_picture.astype(int).tolist(),
        "landmarks_xyz": [None if np.isnan(p[0]) else p.tolist() for p in obs.landmarks_xyz]
        if obs.landmarks_xyz is not None
        else None,
        "garment_pattern": garment_pattern,
        "table_pattern": table_pattern,
        "vertices_sha256": vertices_hash,
        "rgb_sha256": _hash(rgb),
        **(extra or {}),
    }
    atomic_json(out / "gt" / f"{stem(index)}.json", record)
    return record


def _hash(a: np.ndarray) -> str:
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def atomic_json(path: Path, obj: object) -> None:
    """Write ``obj`` as JSON to ``path`` through a temporary file (a reader never sees half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1))
    os.replace(tmp, path)


def check_settings(out: Path, settings: dict[str, object]) -> None:
    """Refuse to complete a folder whose ``manifest.json`` was written with other ``settings``.

    Raises:
        ValueError: naming the folder and each differing setting (old, new).
    """
    manifest_path = out / "manifest.json"
    if manifest_path.is_file():
        old = json.loads(manifest_path.read_text())
        diff = {k: (old.get(k), v) for k, v in settings.items() if old.get(k) != v}
        if diff:
            raise ValueError(f"{out}: existing dataset was made with other settings {diff}; use a new folder")


def atomic_image(path: Path, image: np.ndarray, params: list[int]) -> None:
    """Encode ``image`` by ``path``'s suffix (``cv2.imencode`` with ``params``) and write it atomically.

    Raises:
        OSError: when the image cannot be encoded.
    """
    import cv2

    ok, buf = cv2.imencode(path.suffix, image, params)
    if not ok:
        raise OSError(f"{path}: could not encode image")
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(buf.tobytes())
    os.replace(tmp, path)


def csv_row(record: dict[str, object]) -> list[str]:
    """One ``info.csv`` row (:func:`cml.data.inlab.csv_row`) from a ground-truth record; landmarks that are hidden
    or absent are written as ``0, 0``."""
    px = np.asarray(record["landmarks_px"], np.float64)
    vis = np.asarray(record["landmarks_visible"], np.int64)
    inpic = np.asarray(record["landmarks_in_picture"], np.int64)
    return inlab.csv_row(
        image_name=str(record["image_name"]),
        bbox_px=record["bbox"],  # type: ignore[arg-type]
        split=str(record["split"]),
        category=int(record["category"]),  # type: ignore[call-overload]
        category_type=int(record["category_type"]),  # type: ignore[call-overload]
        landmarks_px=np.where(vis[:, None] > 0, px, 0.0),
        visible=vis,
        in_picture=inpic,
    )


def write_info_csv(out_dir: Path, records: Sequence[dict[str, object]]) -> Path:
    """Write ``info.csv`` atomically (:func:`cml.data.inlab.write_inlab_csv`)."""
    return inlab.write_inlab_csv(out_dir / "info.csv", (csv_row(r) for r in records))


def _work(args: tuple[SynthConfig, int]) -> int:
    cfg, index = args
    make_sample(cfg, index)
    return index


def generate(cfg: SynthConfig) -> dict[str, object]:
    """Generate (or complete) the dataset; return the manifest.

    Raises:
        ValueError: for a bad configuration or an output folder made with different settings.
    """
    cfg.validate()
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    settings = {
        "seed": cfg.seed, "mode": cfg.mode, "width_px": cfg.width_px, "height_px": cfg.height_px,
        "garments": list(cfg.garments), "cameras": list(cfg.cameras), "spacing_m": cfg.spacing,
        "image_format": cfg.image_format, "generator_version": GENERATOR_VERSION,
    }  # fmt: skip
    check_settings(out, settings)
    todo = [i for i in range(cfg.count) if not (out / "gt" / f"{stem(i)}.json").is_file()]
    if cfg.workers == 1 or len(todo) <= 1:
        for i in todo:
            make_sample(cfg, i)
    else:
        with mp.get_context("spawn").Pool(cfg.workers) as pool:
            for _ in pool.imap_unordered(_work, [(cfg, i) for i in todo]):
                pass
    return write_index(out, cfg.count, {"generator": "cml-synth", **settings}, len(todo),
                       ("garment", "state", "split", "camera"))  # fmt: skip


def write_index(
    out: Path, count: int, header: dict[str, object], generated_now: int, count_fields: Sequence[str]
) -> dict[str, object]:
    """Read the ``count`` ground-truth records of a finished folder, write ``info.csv`` and ``manifest.json``
    (``header``, then the count, the In-Lab layout and image-left convention, the MuJoCo version and the number of
    samples per value of each of ``count_fields``); return the manifest."""
    import mujoco

    records = [json.loads((out / "gt" / f"{stem(i)}.json").read_text()) for i in range(count)]
    write_info_csv(out, records)
    manifest: dict[str, object] = {
        **header,
        "count": count,
        "generated_now": generated_now,
        "left_right": "image",
        "format": "inlab-csv",
        "mujoco_version": mujoco.__version__,
        "counts": {f: dict(sorted(Counter(str(r[f]) for r in records).items())) for f in count_fields},
    }
    atomic_json(out / "manifest.json", manifest)
    return manifest


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``cml-synth``."""
    ap = argparse.ArgumentParser(prog="cml-synth", description=__doc__.split("\n\n")[0])
    ap.add_argument("out_dir", help="output folder (resumed when it exists)")
    ap.add_argument("--count", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mode", choices=MODES, default="geometric")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--size", type=int, nargs=2, metavar=("W", "H"), default=(640, 480))
    ap.add_argument("--garments", nargs="+", choices=GARMENT_TYPES, default=list(GARMENT_TYPES))
    ap.add_argument("--cameras", nargs="+", choices=CAMERAS, default=list(CAMERAS))
    ap.add_argument("--spacing", type=float, default=None,
                    help=f"mesh spacing, metres (default per mode: {DEFAULT_SPACING_M})")
    ap.add_argument("--format", choices=("jpg", "png"), default="jpg")
    a = ap.parse_args(argv)
    cfg = SynthConfig(
        out_dir=a.out_dir, count=a.count, seed=a.seed, mode=a.mode, workers=a.workers, width_px=a.size[0],
        height_px=a.size[1], garments=tuple(a.garments), cameras=tuple(a.cameras), spacing_m=a.spacing,
        image_format=a.format,
    )  # fmt: skip
    try:
        manifest = generate(cfg)
    except ValueError as e:
        ap.error(str(e))
    print(json.dumps({k: manifest[k] for k in ("count", "generated_now", "mode", "seed", "counts")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
