"""Speed of the arm-dressing baseline: planning and re-planning per request, the detector per sample, recognition
per utterance.

Medians over repeats of each of the ten simulated poses (noisy motion-capture joints), in one process. Ratios:
re-planning against a fresh plan of the same request; the live detector's per-sample update against the batch
z-score of the same samples; everything against the 10 ms control period of the simulated robot.

    .venv/bin/python benchmarks/bench_arm_dressing.py [--repeats 20] [--docs docs]
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cml.classic.arm_dressing.detectors import BandDetector, ConfidenceBand
from cml.classic.arm_dressing.evaluate import MOCAP_STD_M, default_setup
from cml.classic.arm_dressing.replan import replan_after_snag, replan_arm_moved, snag_offsets
from cml.classic.arm_dressing.scene import POSES, arm_truth
from cml.classic.arm_dressing.sensors import noisy_joints
from cml.classic.report import replace_block
from cml.markdown import markdown_table

CONTROL_PERIOD_MS = 10.0


def timed(fn: Callable[[], object], repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=20, help="timed calls per pose")
    parser.add_argument("--docs", type=Path, default=None, help="also rewrite DOCS/arm_dressing.md's bench section")
    args = parser.parse_args()
    from cml.classic.arm_dressing.planner import plan_dressing

    setup = default_setup()
    rng = np.random.default_rng(0)
    joints = [noisy_joints(arm_truth(p), MOCAP_STD_M, rng) for p in POSES]
    plans = [plan_dressing(j, setup.planner) for j in joints]
    offs = snag_offsets(np.array([1.0, 0.0, 0.0]))["up"]
    ms: dict[str, list[float]] = {"plan": [], "replan_snag": [], "replan_moved": []}
    for _ in range(3):  # warm-up
        plan_dressing(joints[0], setup.planner)
    for j, p in zip(joints, plans, strict=True):
        moved = {k: v + np.array([0.0, 0.0, 0.03]) for k, v in j.items()}
        ms["plan"] += timed(lambda j=j: plan_dressing(j, setup.planner), args.repeats)
        ms["replan_snag"] += timed(lambda p=p: replan_after_snag(p, 0.4 * p.length_m, offs, setup.planner),
                                   args.repeats)  # fmt: skip
        ms["replan_moved"] += timed(lambda m=moved: replan_arm_moved(m, setup.planner), args.repeats)
    # Detector: a band of 20 runs of 1000 samples, 3 channels; a fresh run fed sample by sample and in one batch.
    runs = [rng.normal(0.0, 0.01, (1000, 3)) for _ in range(20)]
    band = ConfidenceBand.fit(runs, window=5)
    stream = rng.normal(0.0, 0.01, (1000, 3))
    live = BandDetector(band)

    def feed() -> None:
        live.reset()
        for x in stream:
            live.update(x)

    per_sample_live = [t / len(stream) for t in timed(feed, args.repeats)]
    per_sample_batch = [t / len(stream) for t in timed(lambda: band.z_scores(stream), args.repeats)]
    rows = []
    plan_ms = float(np.median(ms["plan"]))
    names = {"plan": "plan from joints (eqs. 6-15, 2 cm waypoints, orientations, reach check)",
             "replan_snag": "re-plan after a snag (back off, offset, rest of path)",
             "replan_moved": "re-plan after the arm moved (fresh plan)"}  # fmt: skip
    for key, label in names.items():
        med = float(np.median(ms[key]))
        rows.append([label, f"{med:.3f}", f"{med / plan_ms:.2f}", f"{med / CONTROL_PERIOD_MS:.3f}"])
    live_ms, batch_ms = float(np.median(per_sample_live)), float(np.median(per_sample_batch))
    rows.append(["live detector, per sample (BandDetector.update)", f"{live_ms:.4f}", f"{live_ms / batch_ms:.1f} "
                 "× batch", f"{live_ms / CONTROL_PERIOD_MS:.4f}"])  # fmt: skip
    rows.append(["batch detector, per sample (ConfidenceBand.z_scores)", f"{batch_ms:.5f}", "1 × batch",
                 f"{batch_ms / CONTROL_PERIOD_MS:.5f}"])  # fmt: skip
    try:
        from cml.classic.arm_dressing.speech import Recognizer, SpeechConfig, Voice

        voice = Voice()
        pcm = voice.synthesize("forward", 160)
        closed_ms = 0.0
        for label, config in (("three decoders, no open vocabulary", SpeechConfig(open_vocabulary=False)),
                              ("all four decoders, as used", SpeechConfig())):  # fmt: skip
            rec = Recognizer(config)
            rec.recognize(pcm)
            rec_ms = float(np.median(timed(lambda rec=rec: rec.recognize(pcm), max(3, args.repeats // 4))))
            closed_ms = closed_ms or rec_ms
            rows.append([f"recognize one word ({len(pcm) / 16000:.2f} s of audio; {label})", f"{rec_ms:.1f}",
                         f"{rec_ms / plan_ms:.0f} × plan, {rec_ms / closed_ms:.1f} × three decoders",
                         f"{rec_ms / CONTROL_PERIOD_MS:.1f}"])  # fmt: skip
    except Exception as e:  # noqa: BLE001 - the speech packages may be missing; the rest still stands
        print(f"speech not timed: {e}")
    table = markdown_table(["what", "median ms", "ratio", "of a 10 ms control period"], rows,
                           align=["none", "right", "right", "right"])  # fmt: skip
    cpu = f"{platform.processor() or platform.machine()}, {platform.python_version()}"
    head = (f"`benchmarks/bench_arm_dressing.py --repeats {args.repeats}`: {len(POSES)} poses x {args.repeats} calls, "
            f"medians ({cpu}; this 2-core machine, shared).")
    print(head)
    print(table)
    if args.docs is not None:
        doc = args.docs / "arm_dressing.md"
        doc.write_text(replace_block(doc.read_text(), "arm-dressing-bench", f"{head}\n\n{table}"))
        print(f"rewrote the bench section of {doc}")


if __name__ == "__main__":
    main()
