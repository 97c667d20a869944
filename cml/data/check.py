"""``cml-data check <root>``: scan a dataset, print counts and problems, exit non-zero on any bad sample."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from collections.abc import Sequence

from cml.data.errors import DataError, ProblemReport
from cml.data.readers import FORMATS, read_dataset
from cml.data.schema import load_sample
from cml.data.tables import category_name
from cml.errors import UserError, run_cli


def check_dataset(
    root: str, *, format: str = "auto", left_right: str | None = None
) -> tuple[int, Counter, ProblemReport]:
    """Read every annotation and every image of a dataset.

    Returns:
        ``(number of good samples, per-category counts, report)``.
    """
    report = ProblemReport()
    anns = read_dataset(root, format=format, left_right=left_right, report=report, on_error="skip")  # type: ignore[arg-type]
    counts: Counter = Counter()
    good = 0
    for ann in anns:
        try:
            load_sample(ann, report)
        except DataError as e:
            report.error(e)
            continue
        good += 1
        counts[category_name(ann.category)] += 1
    return good, counts, report


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="cml-data", description="Dataset tools.")
    sub = parser.add_subparsers(dest="command", required=True)
    chk = sub.add_parser("check", help="scan a dataset folder and report problems")
    chk.add_argument("root")
    chk.add_argument("--format", default="auto", choices=("auto", *FORMATS))
    chk.add_argument("--left-right", choices=("wearer", "image"), default=None, help="In-Lab/CTU convention")
    args = parser.parse_args(argv)
    return run_cli("cml-data", lambda: _check(args.root, args.format, args.left_right))


def _check(root: str, format: str, left_right: str | None) -> int:
    good, counts, report = check_dataset(root, format=format, left_right=left_right)
    print(f"{root}: {good} sample(s) read")
    for name, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])):
        print(f"  {name:<14} {n}")
    print(report.summary())
    if good == 0 and not report.errors:
        raise UserError(f"{root}: the dataset holds no sample (an annotation file with a header only?)")
    return 1 if report.errors else 0

if __name__ == "__main__":
    sys.exit(main())
