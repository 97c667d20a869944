"""What each part of ours buys: the stretching grid's "flap over" folded states and crumbled, oracle perception, for
ours, ours with one switch set back at a time, and the paper's method.

``python benchmarks/ablate_manipulation.py --seeds 200 201 ... --out outputs/ablation`` writes ``episodes.jsonl``
(one record per episode, as ``cml-eval-manipulation``) and ``tables.md`` (the summary table, one row per run) and
prints the table and the wall time. Each switch row is ``OURS`` with that one key set to its paper (off) value, so a
row below ours measures what that part adds on top of all the others. Run it on seeds no decision used.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from cml.robot.manipulation import evaluate as E
from cml.robot.manipulation.config import load_config
from cml.robot.manipulation.templates import load_templates

#: One row per part of ours: the key of ``OURS`` and the value that switches it back (the paper's, or off).
SWITCHES: dict[str, Any] = {
    "pair_placement": False,
    "ordering": "paper",
    "stretch": "random",
    "robust_alignment": False,
    "skip_failed_placements": False,
    "recentre": False,
    "recentre_blocked_only": False,
    "recentre_counts_hidden": False,
    "sticky_alignment": False,
}


def ablation_runs() -> list[E.RunSpec]:
    """Ours, ours with each :data:`SWITCHES` entry set back, and the paper's method; flaps over, with crumbled."""
    states = (*E.FOLDED_STATES, "crumbled")
    runs = [E.RunSpec("ours", "oracle", dict(E.OURS), flap="over", states=states)]
    runs += [E.RunSpec(f"ours, {k}={v}", "oracle", {**E.OURS, k: v}, flap="over", states=states)
             for k, v in SWITCHES.items()]  # fmt: skip
    runs.append(E.RunSpec("paper", "oracle", dict(E.PAPER), flap="over", states=states))
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", required=True)
    parser.add_argument("--out", type=Path, default=Path("outputs/ablation"))
    parser.add_argument("--speed", type=E.speed_arg, default=E.EPISODE_SPEED_MPS,
                        help="gripper speed of the carries, m/s")  # fmt: skip
    args = parser.parse_args()
    runs = ablation_runs()
    config, oracle = load_config(None)
    t0 = time.perf_counter()
    records = E.run_grid(runs, E.GRID, args.seeds, config, oracle, load_templates(), progress=False,
                           speed_mps=args.speed)  # fmt: skip
    wall = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "episodes.jsonl").open("w") as f:
        for r in records:
            f.write(json.dumps(r) + "\n")
    table = E.summary_table(records, [r.name for r in runs])
    last = f"{len(records)} episodes, seeds {args.seeds}, carries at {args.speed} m/s, wall time {wall:.0f} s"
    (args.out / "tables.md").write_text(f"{table}\n\n{last}\n")
    print(table)
    print(last)


if __name__ == "__main__":
    main()
