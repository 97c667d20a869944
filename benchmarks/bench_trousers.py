"""Speed of the trousers state estimator at 640x480 on one core: median milliseconds per estimate, per stage.

One simulated dressing stream is rendered at 640x480 (the paper's camera size), then the estimator runs over its
frame pairs with DIS (ultrafast preset) and, as the baseline measured in the same process, with Farneback (the
paper's flow). The database is the evaluation's (``--db``, written by ``cml-eval-dressing``) or, without one, the
stream's own labelled frames. OpenCV and the BLAS libraries are held to one thread.

    .venv/bin/python benchmarks/bench_trousers.py [--repeats 3] [--db outputs/trousers/db_dis.npz] [--docs docs]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from cml.classic.report import replace_block  # noqa: E402
from cml.classic.trousers.config import FlowMethod, TrousersConfig  # noqa: E402
from cml.classic.trousers.estimator import FeatureDatabase, StateEstimator  # noqa: E402
from cml.classic.trousers.evaluate import build_database, stream_features  # noqa: E402
from cml.classic.trousers.trials import Trial, record_stream  # noqa: E402
from cml.markdown import markdown_table  # noqa: E402
from cml.robot.sim.dressing_scene import SceneConfig  # noqa: E402
from cml.robot.sim.mannequin import MannequinPose, MannequinSpec  # noqa: E402

STAGES = ("flow", "segment", "features", "match")


def time_estimator(stream_frames: list[np.ndarray], db: FeatureDatabase, leg_mask: np.ndarray, skin: object,
                   method: FlowMethod, repeats: int) -> dict[str, list[float]]:
    """Stage -> milliseconds of every estimate over ``repeats`` passes; ``total`` per estimate too."""
    cfg = replace(TrousersConfig(), flow=replace(TrousersConfig().flow, method=method))
    out: dict[str, list[float]] = {k: [] for k in (*STAGES, "total")}
    for _ in range(repeats):
        est = StateEstimator(db, leg_mask, skin, cfg)  # type: ignore[arg-type]
        est.update(stream_frames[0])
        for rgb in stream_frames[1:]:
            t0 = time.perf_counter()
            est.update(rgb)
            out["total"].append(1000 * (time.perf_counter() - t0))
        for k in STAGES:
            out[k] += [1000 * v for v in est.timings_s[k]]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--db", type=Path, default=Path("outputs/trousers/db_dis.npz"))
    parser.add_argument("--docs", type=Path, default=None, help="rewrite DOCS/trousers.md's speed section")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    trial = Trial(3, "medium", MannequinSpec(), MannequinPose(), (0.02, 0.0, 0.0))
    stream = record_stream(trial, scene_config=SceneConfig(width_px=640, height_px=480))
    render_s = time.perf_counter() - t0
    assert stream.leg_mask is not None and stream.skin is not None
    frames = [f.rgb for f in stream.frames]
    if args.db.is_file():
        db, db_note = FeatureDatabase.load(args.db), f"the evaluation's database ({args.db})"
    else:
        db = build_database([stream], [stream_features(stream, "dis", TrousersConfig())])
        db_note = "the stream's own labelled frames (no evaluation database found)"
    rows, totals = [], {}
    for method in ("farneback", "dis"):
        t = time_estimator(frames, db, stream.leg_mask, stream.skin, method, args.repeats)
        med = {k: float(np.median(v)) if v else float("nan") for k, v in t.items()}
        totals[method] = med["total"]
        rows.append([method, *(f"{med[k]:.1f}" for k in (*STAGES, "total")), f"{1000 / med['total']:.1f}"])
    for row, method in zip(rows, ("farneback", "dis"), strict=True):
        row.append(f"{totals['farneback'] / totals[method]:.2f}")
    table = markdown_table(["flow", *(f"{k} (ms)" for k in STAGES), "total (ms)", "estimates / s",
                            "speed-up over Farneback"], rows)
    n = (len(frames) - 1) * args.repeats
    head = (f"`python benchmarks/bench_trousers.py --repeats {args.repeats}` on {platform.processor() or 'this CPU'} "
            f"(2 cores shared with other jobs; OpenCV and BLAS on one thread): medians over {n} estimates of a "
            f"640 x 480 stream ({len(frames)} frames, rendered in {render_s:.0f} s), database: {db_note}, "
            f"{len(db)} entries. `segment` is GrabCut at 160 pixels wide (one iteration) with its seeds; "
            f"`features` is Fm + Fr + Fl. The paper needed 2-3 s per estimate on an 8-core 2.4 GHz machine.")
    print(head + "\n\n" + table)
    if args.docs is not None:
        doc = args.docs / "trousers.md"
        doc.write_text(replace_block(doc.read_text(), "trousers-speed", head + "\n\n" + table))
        print(f"rewrote the speed section of {doc}")


if __name__ == "__main__":
    main()
