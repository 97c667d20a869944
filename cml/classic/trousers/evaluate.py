"""``cml-eval-dressing``: the trousers-dressing baseline on simulated streams, against the simulator's ground truth.

1. Database streams (seeds ``0 .. db-1`` per material) and held-out streams (seeds from 10000) are recorded open loop
   (:func:`~cml.classic.trousers.trials.record_stream`): each trial's body, pose, material and robot errors are
   drawn, the physics decides success or failure, every frame is labelled from the simulator's ground truth.
2. Every frame pair gets its features with each flow method (DIS, Farneback); the database holds the labelled
   features of the database streams only.
3. State estimation on the held-out streams, per variant (feature subsets, with and without the transition model,
   Farneback versus DIS): overall state accuracy, success/failure accuracy, phase accuracy, failure-type accuracy
   (on failure frames), detection delay in frames (from the ground-truth failure onset to the first estimated
   failure), detection rate, false alarms per successful run. A frame the estimator cannot judge (no flow) keeps
   the last judged state; the share of such frames is reported.
4. Closed-loop dressing of the held-out trials, without recovery (the open-loop run) and with recovery
   (:func:`~cml.classic.trousers.trials.run_closed_loop`). A trial in which nothing would trigger a recovery (no
   failure estimate, no wrist force above the threshold, checked on its recorded stream with the same estimator)
   runs exactly as without recovery (same seeds, deterministic physics and estimator), so only the others are
   simulated again.
5. Leg fitting: knee and ankle errors against the simulator's joints over every trial's body and pose.
6. Cost: where the simulation time goes.

Usage::

    cml-eval-dressing --out outputs/trousers --db-per-material 8 --test-per-material 30 --docs docs
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from cml.classic.report import (
    Column,
    interval_table,
    json_safe,
    median_with_interval,
    montage,
    rate_with_interval,
    replace_block,
    write_png,
)
from cml.classic.trousers.config import FEATURES, FlowMethod, MatchConfig, TrousersConfig
from cml.classic.trousers.estimator import FeatureDatabase, Matcher
from cml.classic.trousers.features import FlowFeatures, extract_features
from cml.classic.trousers.flow import FlowComputer, UnknownState, draw_flow, segment_clothing, to_grey
from cml.classic.trousers.trials import StreamResult, record_stream, run_closed_loop, sample_trial
from cml.errors import UserError, run_cli
from cml.robot.sim.dressing_states import FAILURE_PHASE, FAILURE_STATES, STATES
from cml.robot.sim.mannequin import joint_positions
from cml.robot.sim.tube import MATERIALS

FLOWS: tuple[FlowMethod, ...] = ("dis", "farneback")
TEST_SEED0 = 10000
#: The wrist-force threshold is this times the largest force in the database's success frames (the knee turn and
#: the start push the rims hard in successful runs too: a lower threshold stops most good runs).
FORCE_MARGIN = 1.1


# ------------------------------------------------------------------------------------------------- features
def stream_features(stream: StreamResult, method: FlowMethod, config: TrousersConfig) -> list[FlowFeatures | None]:
    """Features of every frame pair of ``stream`` (index ``i`` = the pair ending at frame ``i + 1``; None where
    the pair cannot be judged)."""
    if stream.skin is None or stream.leg_mask is None:
        return []
    flow = FlowComputer(method)
    out: list[FlowFeatures | None] = []
    for a, b in zip(stream.frames[:-1], stream.frames[1:], strict=True):
        f = flow(to_grey(a.rgb), to_grey(b.rgb))
        mask = segment_clothing(b.rgb, f, stream.leg_mask, stream.skin, config.flow)
        try:
            out.append(extract_features(f, mask, config.flow, config.features))
        except UnknownState:
            out.append(None)
    return out


def build_database(streams: Sequence[StreamResult], features: Sequence[list[FlowFeatures | None]]) -> FeatureDatabase:
    """The database of the labelled feature sets (each pair labelled with the ground truth of its second frame)."""
    db = FeatureDatabase()
    for s, feats in zip(streams, features, strict=True):
        for i, f in enumerate(feats):
            if f is not None:
                db.add(f, int(s.states[i + 1]))
    return db


def estimate_stream(db: FeatureDatabase, features: list[FlowFeatures | None], match: MatchConfig) -> np.ndarray:
    """``(N,)`` the state a controller acts on after each frame (frame 0: the start, phase 1)."""
    m = Matcher(db, match)
    out = [1]
    for f in features:
        out.append(m.step(f).carried)
    return np.asarray(out, np.int64)


def _phase(states: np.ndarray) -> np.ndarray:
    return np.array([FAILURE_PHASE.get(int(s), int(s)) for s in states])


def score(preds: Sequence[np.ndarray], truths: Sequence[np.ndarray]) -> dict[str, Any]:
    """Frame and stream metrics of estimated against ground-truth states (see the module docstring)."""
    p = np.concatenate(preds) if preds else np.zeros(0, np.int64)
    t = np.concatenate(truths) if truths else np.zeros(0, np.int64)
    fail_t, fail_p = np.isin(t, FAILURE_STATES), np.isin(p, FAILURE_STATES)
    row: dict[str, Any] = {"frames": len(t), "streams": len(truths)}
    for key, flags in (("overall", p == t), ("success_failure", fail_p == fail_t), ("phase", _phase(p) == _phase(t)),
                       ("failure_type", np.where(fail_t, p == t, np.nan))):
        row[key], row[key + "_ci"] = rate_with_interval(flags.astype(np.float64))
    delays, detected, false_alarms = [], [], []
    for pr, tr in zip(preds, truths, strict=True):
        ft = np.flatnonzero(np.isin(tr, FAILURE_STATES))
        fp = np.isin(pr, FAILURE_STATES)
        if len(ft):
            onset = int(ft[0])
            later = np.flatnonzero(fp[onset:])
            detected.append(1.0 if len(later) else 0.0)
            if len(later):
                delays.append(float(later[0]))
        else:
            false_alarms.append(float(np.count_nonzero(fp[1:] & ~fp[:-1]) + int(fp[0])))
    row["delay_frames"], row["delay_frames_ci"] = median_with_interval(delays)
    row["detected"], row["detected_ci"] = rate_with_interval(detected)
    row["failed_streams"] = len(detected)
    row["false_alarms"], row["false_alarms_ci"] = (float(np.mean(false_alarms)) if false_alarms else math.nan,
                                                   _mean_interval(false_alarms))
    row["successful_streams"] = len(false_alarms)
    return row


def _mean_interval(values: Sequence[float], n_boot: int = 2000) -> tuple[float, float]:
    v = np.asarray(values, np.float64)
    if len(v) == 0:
        return (math.nan, math.nan)
    rng = np.random.default_rng(0)
    means = rng.choice(v, size=(n_boot, len(v))).mean(1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def variants() -> list[tuple[str, FlowMethod, MatchConfig]]:
    """The estimation rows: the full method, each feature alone and each pair, no transition model, Farneback."""
    rows: list[tuple[str, FlowMethod, MatchConfig]] = [("all three (DIS)", "dis", MatchConfig())]
    for used in (("Fm",), ("Fr",), ("Fl",), ("Fm", "Fr"), ("Fm", "Fl"), ("Fr", "Fl")):
        w = {k: (1.0 if k in used else 0.0) for k in FEATURES}
        rows.append((" + ".join(used) + " (DIS)", "dis", MatchConfig(weights=w)))
    rows.append(("all three, no transition model (DIS)", "dis", MatchConfig(transitions=False)))
    rows.append(("all three (Farneback)", "farneback", MatchConfig()))
    rows.append(("all three, no transition model (Farneback)", "farneback", MatchConfig(transitions=False)))
    return rows


ESTIMATION_COLUMNS = [
    Column("variant", "variant", align="left"),
    Column("overall", "overall", 100, 0),
    Column("success/failure", "success_failure", 100, 0),
    Column("phase", "phase", 100, 0),
    Column("failure type", "failure_type", 100, 0),
    Column("detected", "detected", 100, 0),
    Column("delay (frames)", "delay_frames", 1, 1),
    Column("false alarms / successful run", "false_alarms", 1, 2),
]
CLOSED_COLUMNS = [
    Column("material", "material", align="left"),
    Column("trials", "trials", align="right"),
    Column("without recovery", "no_recovery", 100, 0),
    Column("with recovery", "recovery", 100, 0),
    Column("recoveries / trial", "recoveries", 1, 2),
]
LEG_COLUMNS = [
    Column("legs", "group", align="left"),
    Column("n", "n", align="right"),
    Column("knee error (mm)", "knee_mm", 1, 0),
    Column("ankle error (mm)", "ankle_mm", 1, 0),
    Column("knee p90 (mm)", "knee_p90", align="right"),
    Column("ankle p90 (mm)", "ankle_p90", align="right"),
]


def leg_errors(streams: Sequence[StreamResult]) -> list[dict[str, Any]]:
    """Per fitted leg: knee and ankle error (mm) against the simulator's joints, and the leg's shin length."""
    out = []
    for s in streams:
        if s.legs is None:
            out.append({"seed": s.trial.seed, "side": "both", "fitted": False})
            continue
        truth = joint_positions(s.trial.spec, s.trial.pose)
        for side, leg in s.legs.items():
            out.append({
                "seed": s.trial.seed, "side": side, "fitted": True,
                "knee_mm": 1000 * float(np.linalg.norm(leg.knee - truth[f"mannequin_{side}_knee"])),
                "ankle_mm": 1000 * float(np.linalg.norm(leg.ankle - truth[f"mannequin_{side}_ankle"])),
                "shin_m": s.trial.spec.shin_length_m,
            })
    return out


def leg_rows(errors: list[dict[str, Any]]) -> list[dict[str, Any]]:
    fitted = [e for e in errors if e["fitted"]]
    shins = np.array([e["shin_m"] for e in fitted])
    cuts = np.quantile(shins, [1 / 3, 2 / 3]) if len(shins) else [0, 0]
    groups = [("all", fitted), ("short shins", [e for e in fitted if e["shin_m"] < cuts[0]]),
              ("middle", [e for e in fitted if cuts[0] <= e["shin_m"] < cuts[1]]),
              ("long shins", [e for e in fitted if e["shin_m"] >= cuts[1]])]
    rows = []
    for name, g in groups:
        k = [e["knee_mm"] for e in g]
        a = [e["ankle_mm"] for e in g]
        row: dict[str, Any] = {"group": name, "n": len(g)}
        row["knee_mm"], row["knee_mm_ci"] = median_with_interval(k)
        row["ankle_mm"], row["ankle_mm_ci"] = median_with_interval(a)
        row["knee_p90"] = f"{np.quantile(k, 0.9):.0f}" if k else "—"
        row["ankle_p90"] = f"{np.quantile(a, 0.9):.0f}" if a else "—"
        rows.append(row)
    return rows


def _keep_gallery_frames(stream: StreamResult, gallery: dict[int, tuple[StreamResult, int]]) -> None:
    """Keep, for every state not yet in ``gallery``, the middle frame of its frames in ``stream`` (with the frame
    before it); then drop the stream's other frames (memory)."""
    keep: set[int] = set()
    if stream.skin is not None:
        for state in STATES:
            idx = np.flatnonzero(stream.states == state)
            idx = idx[idx > 0]
            if state not in gallery and len(idx):
                i = int(idx[len(idx) // 2])
                gallery[state] = (stream, i)
                keep |= {i - 1, i}
    for i, fr in enumerate(stream.frames):
        if i not in keep:
            fr.rgb = fr.rgb[:0]
            fr.mask = fr.mask[:0]


def _gallery(gallery: dict[int, tuple[StreamResult, int]], config: TrousersConfig) -> np.ndarray | None:
    """One frame per state (the middle of its first run in the streams) with the DIS flow and clothing region."""
    import cv2

    tiles = []
    flow = FlowComputer("dis")
    for state in sorted(gallery):
        s, i = gallery[state]
        a, b = s.frames[i - 1].rgb, s.frames[i].rgb
        f = flow(to_grey(a), to_grey(b))
        assert s.skin is not None and s.leg_mask is not None
        mask = segment_clothing(b, f, s.leg_mask, s.skin, config.flow)
        tile = cv2.resize(draw_flow(b, f, mask, step_px=6, scale=3.0), (320, 240), interpolation=cv2.INTER_NEAREST)
        cv2.putText(tile, f"{state} {STATES[state]}", (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
        tiles.append(tile)
    return montage(tiles, 4, 320) if tiles else None


def run(db_per_material: int, test_per_material: int, materials: Sequence[str], seed: int,
        config: TrousersConfig | None = None, log: Any = print) -> dict[str, Any]:
    """The whole evaluation; returns the summaries (tables as Markdown under ``tables``)."""
    cfg = config or TrousersConfig()
    t_start = time.perf_counter()
    db_streams: list[StreamResult] = []
    test_streams: list[StreamResult] = []
    feats: dict[str, tuple[list[list[FlowFeatures | None]], list[list[FlowFeatures | None]]]] = {
        m: ([], []) for m in FLOWS}
    gallery: dict[int, tuple[StreamResult, int]] = {}
    t_feat = 0.0
    for group, n, seed0, out in (("database", db_per_material, seed, db_streams),
                                 ("held-out", test_per_material, seed + TEST_SEED0, test_streams)):
        for mi, mat in enumerate(materials):
            for k in range(n):
                s = record_stream(sample_trial(seed0 + 1000 * mi + k, mat), cfg)
                t0 = time.perf_counter()
                for m in FLOWS:
                    feats[m][0 if group == "database" else 1].append(stream_features(s, m, cfg))
                t_feat += time.perf_counter() - t0
                _keep_gallery_frames(s, gallery)
                out.append(s)
            log(f"{group} streams, {mat}: {n} recorded ({time.perf_counter() - t_start:.0f} s)")
    t_sim = time.perf_counter() - t_start - t_feat
    dbs = {m: build_database(db_streams, feats[m][0]) for m in FLOWS}
    truths = [s.states for s in test_streams if len(s.frames)]
    est_rows, preds_main = [], None
    for name, method, match in variants():
        preds = [estimate_stream(dbs[method], f, match) for s, f in zip(test_streams, feats[method][1], strict=True)
                 if len(s.frames)]
        row = {"variant": name, **score(preds, truths)}
        est_rows.append(row)
        if preds_main is None:
            preds_main = preds
    unknown = [f is None for fs in feats["dis"][1] for f in fs]
    # Wrist force threshold from the database's success frames.
    forces = [float(np.max(np.linalg.norm(fr.truth.force_n, axis=1))) for s in db_streams
              for fr, st in zip(s.frames, s.states, strict=True) if st in (1, 2, 3, 4)]
    threshold = FORCE_MARGIN * float(np.max(forces)) if forces else math.inf
    loop_cfg = replace(cfg, recovery=replace(cfg.recovery, force_threshold_n=threshold))
    # Closed loop.
    assert preds_main is not None
    closed: list[dict[str, Any]] = []
    tested = [s for s in test_streams if len(s.frames)]
    t_loop0 = time.perf_counter()
    for s, pred in zip(tested, preds_main, strict=True):
        f = np.array([float(np.max(np.linalg.norm(fr.truth.force_n, axis=1))) for fr in s.frames])
        trigger = bool(np.isin(pred, FAILURE_STATES).any() or (f > threshold).any())
        rec = {"seed": s.trial.seed, "material": s.trial.material, "no_recovery": float(s.success),
               "triggered": trigger, "recovery": float(s.success), "recoveries": 0.0, "triggers": []}
        if trigger:
            r = run_closed_loop(s.trial, dbs["dis"], loop_cfg)
            log(f"closed loop with recovery, seed {s.trial.seed} ({s.trial.material}): success {r.success} after "
                f"{r.recoveries} recoveries {r.triggers} (without: {s.success})")
            rec.update(recovery=float(r.success), recoveries=float(r.recoveries), triggers=r.triggers)
        closed.append(rec)
    for s in test_streams:
        if not len(s.frames):
            closed.append({"seed": s.trial.seed, "material": s.trial.material, "no_recovery": 0.0, "recovery": 0.0,
                           "recoveries": 0.0, "triggered": False, "triggers": [], "fit_error": s.fit_error})
    t_loop = time.perf_counter() - t_loop0
    closed_rows = []
    for mat in [*materials, "all"]:
        g = [c for c in closed if mat == "all" or c["material"] == mat]
        row = {"material": mat, "trials": len(g)}
        row["no_recovery"], row["no_recovery_ci"] = rate_with_interval([c["no_recovery"] for c in g])
        row["recovery"], row["recovery_ci"] = rate_with_interval([c["recovery"] for c in g])
        row["recoveries"], row["recoveries_ci"] = (float(np.mean([c["recoveries"] for c in g])) if g else math.nan,
                                                   _mean_interval([c["recoveries"] for c in g]))
        closed_rows.append(row)
    errors = leg_errors([*db_streams, *test_streams])
    all_streams = [*db_streams, *test_streams]
    cost = {
        "streams": len(all_streams),
        "sim_time_s": float(sum(s.frames[-1].truth.time_s for s in all_streams if s.frames)),
        "physics_s": float(sum(s.wall_s["physics"] for s in all_streams)),
        "render_s": float(sum(s.wall_s["render"] for s in all_streams)),
        "fit_s": float(sum(s.wall_s["fit"] for s in all_streams)),
        "record_s": t_sim, "features_s": t_feat, "closed_loop_s": t_loop,
        "frames": int(sum(len(s.frames) for s in all_streams)),
        "total_s": time.perf_counter() - t_start,
    }
    outcome_counts: dict[str, int] = {}
    for s in test_streams:
        final = STATES[int(s.states[-1])] if len(s.states) else "no legs"
        outcome_counts[final] = outcome_counts.get(final, 0) + 1
    return {
        "estimation": est_rows, "closed_loop": closed_rows, "closed_records": closed, "legs": leg_rows(errors),
        "leg_records": errors, "cost": cost, "force_threshold_n": threshold,
        "unknown_share": float(np.mean(unknown)) if unknown else math.nan,
        "database": {m: dbs[m].counts() for m in FLOWS}, "held_out_final_states": outcome_counts,
        "gallery": _gallery(gallery, cfg), "db_dis": dbs["dis"],
        "n": {"db_per_material": db_per_material, "test_per_material": test_per_material,
              "materials": list(materials), "seed": seed},
    }


def tables(result: dict[str, Any]) -> dict[str, str]:
    """The Markdown tables of a :func:`run` result."""
    return {
        "estimation": interval_table(result["estimation"], ESTIMATION_COLUMNS),
        "closed_loop": interval_table(result["closed_loop"], CLOSED_COLUMNS),
        "legs": interval_table(result["legs"], LEG_COLUMNS),
    }


def cost_text(result: dict[str, Any]) -> str:
    c = result["cost"]
    per = c["streams"] or 1
    return (
        f"{c['streams']} streams, {c['frames']} frames at 160 x 120 and 10 fps, {c['sim_time_s']:.0f} s simulated: "
        f"physics {c['physics_s']:.0f} s ({1000 * c['physics_s'] / max(1, c['sim_time_s'] * 100):.1f} ms per 10 ms "
        f"step), rendering and ground truth {c['render_s']:.0f} s ({1000 * c['render_s'] / max(1, c['frames']):.0f} "
        f"ms per frame), leg fitting {c['fit_s']:.0f} s ({c['fit_s'] / per:.2f} s per trial, with its depth "
        f"render); recording {c['record_s']:.0f} s in all, features of every frame pair with both flows "
        f"{c['features_s']:.0f} s, closed-loop reruns {c['closed_loop_s']:.0f} s; total {c['total_s']:.0f} s."
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``cml-eval-dressing``: print the tables; write ``metrics.json``, ``tables.md`` and the gallery."""
    return run_cli("cml-eval-dressing", lambda: _main(argv))


def _main(argv: Sequence[str] | None) -> int:
    parser = argparse.ArgumentParser(prog="cml-eval-dressing", description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--db-per-material", type=int, default=8, help="database streams per material")
    parser.add_argument("--test-per-material", type=int, default=30, help="held-out trials per material (>= 30)")
    parser.add_argument("--materials", nargs="*", default=list(MATERIALS), help="trouser materials")
    parser.add_argument("--seed", type=int, default=0, help="base seed")
    parser.add_argument("--docs", type=Path, default=None, help="also rewrite DOCS/trousers.md and its gallery")
    args = parser.parse_args(argv)
    if args.db_per_material < 1 or args.test_per_material < 1:
        raise UserError("--db-per-material and --test-per-material must be at least 1")
    bad = [m for m in args.materials if m not in MATERIALS]
    if bad or not args.materials:
        raise UserError(f"unknown material(s) {bad}; known: {list(MATERIALS)}")
    if args.docs is not None and not (args.docs / "trousers.md").is_file():
        raise UserError(f"--docs {args.docs}: no trousers.md there")
    result = run(args.db_per_material, args.test_per_material, args.materials, args.seed)
    t = tables(result)
    text = (f"state estimation on {result['estimation'][0]['streams']} held-out streams "
            f"({result['estimation'][0]['frames']} frames; {100 * result['unknown_share']:.0f} % of frame pairs "
            f"not judged, DIS):\n\n{t['estimation']}\nclosed loop (wrist-force threshold "
            f"{result['force_threshold_n']:.0f} N):\n\n{t['closed_loop']}\nleg fitting:\n\n{t['legs']}\n"
            f"cost: {cost_text(result)}\n")
    print(text)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    gallery = result.pop("gallery")
    if gallery is not None:
        write_png(out / "trousers_gallery.png", gallery)
    db = result.pop("db_dis")
    db.save(out / "db_dis.npz")
    (out / "metrics.json").write_text(json.dumps(json_safe(result), indent=1))
    (out / "tables.md").write_text(text)
    if args.docs is not None:
        doc = args.docs / "trousers.md"
        cmd = (f"cml-eval-dressing --db-per-material {args.db_per_material} --test-per-material "
               f"{args.test_per_material} --seed {args.seed}"
               + ("" if list(args.materials) == list(MATERIALS) else f" --materials {' '.join(args.materials)}"))
        n_db = sum(result["database"]["dis"].values())
        head = (f"`{cmd}` on this machine (2 shared CPU cores); database: {n_db} labelled frame pairs from "
                f"{args.db_per_material * len(args.materials)} streams, entries per state "
                f"{result['database']['dis']}; held-out final states {result['held_out_final_states']}.")
        body = doc.read_text()
        body = replace_block(body, "trousers-estimation",
                             f"{head}\n\n{100 * result['unknown_share']:.0f} % of the held-out frame pairs were not "
                             f"judged (no flow in the clothing region: the rims at rest).\n\n{t['estimation']}")
        body = replace_block(body, "trousers-closed-loop",
                             f"`{cmd}`; wrist-force threshold {result['force_threshold_n']:.0f} N "
                             f"({FORCE_MARGIN} x the largest in the database's success frames).\n\n"
                             f"{t['closed_loop']}")
        body = replace_block(body, "trousers-legs", f"`{cmd}`, every trial's fitted legs:\n\n{t['legs']}")
        body = replace_block(body, "trousers-cost", f"`{cmd}`: {cost_text(result)}")
        doc.write_text(body)
        if gallery is not None:
            write_png(args.docs / "trousers_gallery.png", gallery)
        print(f"rewrote the generated sections of {doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
