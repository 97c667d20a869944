"""Contact sheets: every garment in every initial state with its ground-truth landmarks, and realistic renderings
beside the real robot images they imitate.

``python -m cml.robot.sim.contact_sheet docs/sim_contact_sheet.png`` (rows: garments; columns: states; top camera,
front camera for ``hanging``). Green circle = visible landmark, red = in the picture but occluded; labels are
:data:`~cml.data.tables.LANDMARK_SHORT`.

``python -m cml.robot.sim.contact_sheet docs/sim_vs_real.jpg --beside-real data/realistic``: rows of real In-Lab
images, realistic In-Lab-scene renderings, real CTU images and realistic CTU-scene renderings (the real images are
read from the shared data folder, ``$CML_SHARED_DATA``; nothing is drawn on any tile).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cml.data.tables import LANDMARK_SHORT
from cml.robot.sim.garments import GARMENT_TYPES, make_garment
from cml.robot.sim.scene import DEFAULT_CAMERAS
from cml.robot.sim.states import INITIAL_STATES


def render_sheet(tile_px: tuple[int, int] = (256, 192), spacing_m: float = 0.04, seed: int = 0) -> np.ndarray:
    """(rows * h + header, cols * w, 3) uint8 BGR contact sheet."""
    import cv2

    from cml.robot.sim.world import GarmentWorld

    w, h = tile_px
    cams = tuple(c.with_size(2 * w, 2 * h) for c in DEFAULT_CAMERAS)
    rows = []
    for kind in GARMENT_TYPES:
        world = GarmentWorld(make_garment(kind, spacing_m=spacing_m), cameras=cams)
        tiles = []
        for state in INITIAL_STATES:
            world.reset(state, seed=seed)
            obs = world.observe("front" if state == "hanging" else "top", depth=False, mask=False)
            img = np.ascontiguousarray(obs.rgb[..., ::-1])
            assert obs.landmarks_px is not None and obs.landmarks_visible is not None
            assert obs.landmarks_in_picture is not None
            for k in np.flatnonzero(obs.landmarks_in_picture):
                p = tuple(int(round(c)) for c in obs.landmarks_px[k])
                colour = (0, 220, 0) if obs.landmarks_visible[k] else (0, 0, 255)
                cv2.circle(img, p, 7, colour, 2, cv2.LINE_AA)
                cv2.putText(img, LANDMARK_SHORT[k], (p[0] + 8, p[1] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1)
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
            cv2.putText(img, f"{kind} / {state}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1)
            tiles.append(img)
        world.close()
        rows.append(np.concatenate(tiles, axis=1))
    return np.concatenate(rows, axis=0)


def _tile(path: Path, size: tuple[int, int], label: str) -> np.ndarray:
    """An image file cropped to the tile's aspect ratio about its centre, resized, labelled in its corner."""
    import cv2

    from cml.data.io import read_image

    img = np.ascontiguousarray(read_image(path)[..., ::-1])
    w, h = size
    ih, iw = img.shape[:2]
    cw, ch = min(iw, int(round(ih * w / h))), min(ih, int(round(iw * h / w)))
    x0, y0 = (iw - cw) // 2, (ih - ch) // 2
    out = cv2.resize(img[y0 : y0 + ch, x0 : x0 + cw], (w, h), interpolation=cv2.INTER_AREA)
    cv2.rectangle(out, (0, 0), (8 + 7 * len(label), 18), (0, 0, 0), -1)
    cv2.putText(out, label, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def render_realism_sheet(
    synth_root: Path, shared_root: Path, per_row: int = 4, tile_px: tuple[int, int] = (240, 180)
) -> np.ndarray:
    """(4 * h, per_row * w, 3) uint8 BGR: real In-Lab, synthetic In-Lab scene, real CTU, synthetic CTU scene.

    Real images: the first ``per_row`` In-Lab images and every CTU colour image (up to ``per_row``) by file name;
    synthetic: the first ``per_row`` samples of each scene in ``synth_root`` (a ``cml-synth --mode realistic``
    dataset) by index.

    Raises:
        FileNotFoundError: when a folder is missing or holds too few images, naming it.
    """
    inlab = sorted((shared_root / "inlab-dev" / "images").glob("*.jpg"))[:per_row]
    ctu = sorted((shared_root / "ctu-samples").glob("cloC*.png"))[:per_row]
    scenes: dict[str, list[Path]] = {"scene:lab": [], "scene:floor": []}
    for gt in sorted((synth_root / "gt").glob("*.json")):
        rec = json.loads(gt.read_text())
        group = scenes.get(str(rec.get("table_pattern")))
        if group is not None and len(group) < per_row:
            group.append(synth_root / "images" / str(rec["image_name"]))
        if all(len(g) == per_row for g in scenes.values()):
            break
    lab, floor = scenes["scene:lab"], scenes["scene:floor"]
    rows = [("real In-Lab", inlab), ("synthetic lab scene", lab), ("real CTU", ctu), ("synthetic CTU scene", floor)]
    for name, paths in rows:
        if not paths:
            where = shared_root if name.startswith("real") else synth_root
            raise FileNotFoundError(f"{where}: no images for the row {name!r}")
    sheet = []
    for name, paths in rows:
        tiles = [_tile(p, tile_px, f"{name} {p.stem}") for p in paths]
        tiles += [np.zeros((tile_px[1], tile_px[0], 3), np.uint8)] * (per_row - len(tiles))
        sheet.append(np.concatenate(tiles, axis=1))
    return np.concatenate(sheet, axis=0)


def main(argv: Sequence[str] | None = None) -> int:
    import cv2

    from cml.paths import shared_data_root

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="PNG path")
    ap.add_argument("--tile", type=int, nargs=2, default=None, metavar=("W", "H"))
    ap.add_argument("--beside-real", metavar="SYNTH_DIR", default=None,
                    help="a cml-synth --mode realistic folder: draw its samples beside the real images instead")
    a = ap.parse_args(argv)
    tile = a.tile or ((240, 180) if a.beside_real else (256, 192))
    tile_px = (int(tile[0]), int(tile[1]))
    if a.beside_real:
        try:
            sheet = render_realism_sheet(Path(a.beside_real), shared_data_root(), tile_px=tile_px)
        except FileNotFoundError as e:
            ap.error(str(e))
    else:
        sheet = render_sheet(tile_px)
    png = a.out.lower().endswith(".png")
    params = [int(cv2.IMWRITE_PNG_COMPRESSION), 9] if png else [int(cv2.IMWRITE_JPEG_QUALITY), 90]
    if not cv2.imwrite(a.out, sheet, params):
        raise SystemExit(f"could not write {a.out}")
    print(f"wrote {a.out} {sheet.shape[1]}x{sheet.shape[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
