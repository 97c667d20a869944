"""Clear errors for bad input, and the report that counts skipped samples and repairs."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from cml.errors import UserError

OnError = Literal["raise", "skip"]


class DataError(UserError):
    """A bad sample or annotation, with the file (and line) it came from (a :class:`~cml.errors.UserError`).

    Args:
        path: the offending file.
        problem: what is wrong, in words.
        line: 1-based line number in ``path`` where applicable.
    """

    def __init__(self, path: str | Path, problem: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.problem = problem
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {problem}")

    @property
    def where(self) -> str:
        return f"{self.path}:{self.line}" if self.line is not None else self.path

    @classmethod
    def at(cls, source: str, problem: str) -> DataError:
        """An error at a ``file:line`` (or plain ``file``) source string, as records carry it."""
        head, sep, tail = source.rpartition(":")
        if sep and tail.isdigit():
            return cls(head, problem, int(tail))
        return cls(source, problem)


def raise_or_record(err: DataError, report: ProblemReport | None, on_error: OnError) -> None:
    """The one bad-input policy: ``"raise"`` re-raises ``err``; ``"skip"`` records it in ``report``."""
    if on_error == "raise":
        raise err
    if report is not None:
        report.error(err)


@dataclass
class Problem:
    where: str
    problem: str
    severity: Literal["error", "warning"]


@dataclass
class ProblemReport:
    """Collects skipped (bad) samples and repaired defects; printed at the end of a run.

    A problem is recorded once however often it is met (the same sample read by the reader and again by the
    dataset, or in every epoch), so the counts are counts of samples and defects, not of reads.
    """

    problems: list[Problem] = field(default_factory=list)
    _seen: set[tuple[str, str, str]] = field(default_factory=set, repr=False, compare=False)

    def _add(self, problem: Problem) -> None:
        key = (problem.where, problem.problem, problem.severity)
        if key not in self._seen:
            self._seen.add(key)
            self.problems.append(problem)

    def error(self, err: DataError | str, problem: str | None = None) -> None:
        if isinstance(err, DataError):
            self._add(Problem(err.where, err.problem, "error"))
        else:
            self._add(Problem(err, problem or "", "error"))

    def warn(self, where: str, problem: str) -> None:
        self._add(Problem(where, problem, "warning"))

    def extend(self, other: ProblemReport) -> None:
        for problem in other.problems:
            self._add(problem)

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "warning"]

    def summary(self, max_lines: int = 20) -> str:
        """Human-readable summary: every error (up to ``max_lines``) and warning counts per kind."""
        lines = [f"{len(self.errors)} bad sample(s), {len(self.warnings)} repaired defect(s)"]
        for p in self.errors[:max_lines]:
            lines.append(f"  ERROR {p.where}: {p.problem}")
        if len(self.errors) > max_lines:
            lines.append(f"  ... and {len(self.errors) - max_lines} more errors")
        kinds = Counter(p.problem.split(":")[0] for p in self.warnings)
        for kind, n in kinds.most_common():
            lines.append(f"  repaired x{n}: {kind}")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, object]:
        return {
            "bad": len(self.errors),
            "repaired": len(self.warnings),
            "errors": [{"where": p.where, "problem": p.problem} for p in self.errors],
            "repairs": dict(Counter(p.problem.split(":")[0] for p in self.warnings)),
        }
