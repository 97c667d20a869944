"""Contact sheet: every garment in every initial state, ground-truth landmarks drawn.

``python -m cml.robot.sim.contact_sheet docs/sim_contact_sheet.png`` (rows: garments; columns: states; top camera,
front camera for ``hanging``). Green circle = visible landmark, red = in the picture but occluded; labels are
:data:`~cml.data.tables.LANDMARK_SHORT`.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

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


def main(argv: Sequence[str] | None = None) -> int:
    import cv2

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="PNG path")
    ap.add_argument("--tile", type=int, nargs=2, default=(256, 192), metavar=("W", "H"))
    a = ap.parse_args(argv)
    sheet = render_sheet(tuple(a.tile))
    if not cv2.imwrite(a.out, sheet, [int(cv2.IMWRITE_PNG_COMPRESSION), 9]):
        raise SystemExit(f"could not write {a.out}")
    print(f"wrote {a.out} {sheet.shape[1]}x{sheet.shape[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
