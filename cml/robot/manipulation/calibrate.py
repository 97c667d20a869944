"""Choose a perception's certainty limits on seeds that are not reported.

The policy trusts a landmark when ``U_i < landmark_limit_m2`` and a category when its probability is at least
``class_limit`` (the paper chose both empirically). The oracle's values mean nothing for a network, whose heatmaps
are never as sharp as the oracle's 5 mm, so the network gets its own, chosen here from data:

* every initial state of the grid (both flap readings of the folded states) x garment x seed is reset, observed by
  the top camera and analysed with the network, exactly as the first step of an episode;
* a relevant landmark (one its garment's template has) is *right* when its table-plane position is within
  ``tolerance_m`` of the simulator's true landmark; the landmark limit is the ``U`` threshold with the largest
  Youden index ``TPR - FPR`` for calling right landmarks certain (ties: the smaller limit);
* the category is *right* when it names the garment's template category; the class limit is the probability
  threshold with the largest Youden index for calling right categories certain.

``python -m cml.robot.manipulation.calibrate --onnx model.onnx --seeds 100 101 102 --out limits.yaml`` prints the
table of the candidates and writes ``{policy: {landmark_limit_m2, class_limit}}`` with the provenance as comments;
``cml-eval-manipulation --onnx model.onnx --network-config limits.yaml`` runs the network's rows with it. The seeds of
the reported grid (0-4) must not be used here.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cml.errors import UserError, run_cli
from cml.robot.manipulation.analysis import OnnxPerception, analyse
from cml.robot.manipulation.config import StretchConfig, load_config
from cml.robot.manipulation.evaluate import FLAPS, GRID, build_world, reset_world
from cml.robot.manipulation.oracle import category_name
from cml.robot.manipulation.templates import load_templates
from cml.robot.sim.garments import GARMENT_TYPES

#: Seeds of the reported grid: refused here.
REPORTED_SEEDS = frozenset(range(5))


def collect(onnx: str | Path, seeds: Sequence[int], config: StretchConfig, spacing_m: float = 0.05,
            garments: Sequence[str] = GARMENT_TYPES) -> dict[str, np.ndarray]:  # fmt: skip
    """Per relevant landmark of every initial observation: ``u`` (its U, m²) and ``right`` (within ``tolerance_m``
    of the truth); per observation: ``prob`` (category probability) and ``cat_right``."""
    templates = load_templates()
    u, right, prob, cat_right = [], [], [], []
    perception = OnnxPerception(onnx, rotations_deg=config.network_rotations_deg)
    for garment in garments:
        world = build_world(garment, spacing_m)
        try:
            for state, applies in GRID.items():
                if garment not in applies:
                    continue
                for flap in FLAPS if state.startswith("folded") else ("under",):
                    for seed in seeds:
                        reset_world(world, state, seed, flap)
                        obs = world.observe(config.camera, depth=False, mask=False)
                        if obs.landmarks_xyz is None:
                            raise ValueError("calibration needs an observation with ground truth (a simulator's)")
                        a = analyse(obs, perception, config)
                        truth = category_name(int(obs.meta.get("category", -1)))  # type: ignore[call-overload]
                        template = templates[truth]
                        prob.append(a.category_prob)
                        cat_right.append(a.category == truth)
                        err = np.linalg.norm(a.landmarks_xy_m - obs.landmarks_xyz[:, :2], axis=1)
                        rel = template.relevant
                        u.extend(np.nan_to_num(a.uncertainty_m2[rel], nan=np.inf).tolist())
                        right.extend((np.nan_to_num(err[rel], nan=np.inf) <= config.tolerance_m).tolist())
        finally:
            world.close()
    return {"u": np.asarray(u), "right": np.asarray(right, bool), "prob": np.asarray(prob),
            "cat_right": np.asarray(cat_right, bool)}  # fmt: skip


def youden(scores: np.ndarray, positive: np.ndarray, candidates: np.ndarray, below: bool) -> np.ndarray:
    """Youden index ``TPR - FPR`` of calling ``scores < c`` (``below``) or ``scores >= c`` positive, per candidate."""
    pos, neg = max(int(positive.sum()), 1), max(int((~positive).sum()), 1)
    out = []
    for c in candidates:
        called = scores < c if below else scores >= c
        out.append((called & positive).sum() / pos - (called & ~positive).sum() / neg)
    return np.asarray(out)


def choose(data: dict[str, np.ndarray]) -> dict[str, Any]:
    """The limits with the largest Youden index (ties: the stricter limit) and the candidate tables."""
    u_cands = np.array([1e-4, 2e-4, 4e-4, 6e-4, 8e-4, 1e-3, 1.5e-3, 2e-3, 3e-3, 4e-3, 6e-3, 8e-3, 1.2e-2])
    c_cands = np.round(np.arange(0.1, 0.96, 0.05), 2)
    ju = youden(data["u"], data["right"], u_cands, below=True)
    jc = youden(data["prob"], data["cat_right"], c_cands, below=False)
    iu = int(np.flatnonzero(ju >= ju.max() - 1e-12)[0])
    ic = int(np.flatnonzero(jc >= jc.max() - 1e-12)[-1])
    rows_u = [(float(c), float(j), float((data["u"] < c).mean()), float(data["right"][data["u"] < c].mean())
               if (data["u"] < c).any() else float("nan")) for c, j in zip(u_cands, ju, strict=True)]  # fmt: skip
    rows_c = [(float(c), float(j), float((data["prob"] >= c).mean()),
               float(data["cat_right"][data["prob"] >= c].mean()) if (data["prob"] >= c).any() else float("nan"))
              for c, j in zip(c_cands, jc, strict=True)]  # fmt: skip
    return {"landmark_limit_m2": float(u_cands[iu]), "class_limit": float(c_cands[ic]), "rows_u": rows_u,
            "rows_c": rows_c}  # fmt: skip


def render(data: dict[str, np.ndarray], chosen: dict[str, Any]) -> str:
    lines = [f"{len(data['u'])} relevant landmarks, {data['right'].mean():.1%} within tolerance; "
             f"{len(data['prob'])} observations, category right {data['cat_right'].mean():.1%}", "",
             "| landmark limit m² | Youden J | share certain | right among certain |",
             "|---:|---:|---:|---:|"]  # fmt: skip
    lines += [f"| {c:.1e} | {j:.3f} | {s:.1%} | {r:.1%} |" for c, j, s, r in chosen["rows_u"]]
    lines += ["", "| class limit | Youden J | share certain | right among certain |", "|---:|---:|---:|---:|"]
    lines += [f"| {c:.2f} | {j:.3f} | {s:.1%} | {r:.1%} |" for c, j, s, r in chosen["rows_c"]]
    lines += ["", f"chosen: landmark_limit_m2 {chosen['landmark_limit_m2']:.1e}, "
              f"class_limit {chosen['class_limit']:.2f}"]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cml.robot.manipulation.calibrate", description=__doc__)
    p.add_argument("--onnx", type=Path, required=True)
    p.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102])
    p.add_argument("--spacing", type=float, default=0.05)
    p.add_argument("--config", type=Path, default=None)
    p.add_argument("--out", type=Path, required=True, help="YAML with the chosen policy limits")
    p.add_argument("--rotations-deg", type=float, nargs="+", default=None,
                   help="calibrate the network with its turned views (network_rotations_deg; written to --out)")
    args = p.parse_args(argv)

    def body() -> int:
        used = REPORTED_SEEDS.intersection(args.seeds)
        if used:
            raise UserError(f"seeds {sorted(used)} are the reported grid's; calibrate on others")
        rotations = {} if args.rotations_deg is None else {"network_rotations_deg": list(args.rotations_deg)}
        config, _ = load_config(args.config, rotations)
        data = collect(args.onnx, args.seeds, config, args.spacing)
        chosen = choose(data)
        table = render(data, chosen)
        print(table)
        sha = hashlib.sha256(Path(args.onnx).read_bytes()).hexdigest()[:16]
        header = [f"# Certainty limits for {Path(args.onnx).name} (sha256 {sha}...), chosen by",
                  f"# python -m cml.robot.manipulation.calibrate on seeds {args.seeds} (not the reported grid's):"]
        header += ["# " + ln if ln else "#" for ln in table.splitlines()]
        body_yaml = (f"policy:\n  landmark_limit_m2: {chosen['landmark_limit_m2']:.1e}\n"
                     f"  class_limit: {chosen['class_limit']:.2f}\n")  # fmt: skip
        if config.network_rotations_deg:  # the limits hold for the perception they were chosen with
            body_yaml += f"  network_rotations_deg: {[float(a) for a in config.network_rotations_deg]}\n"
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(header) + "\n" + body_yaml)
        print(f"wrote {args.out}")
        return 0

    return run_cli("calibrate", body)


if __name__ == "__main__":
    sys.exit(main())
