"""The states of trousers dressing (the paper's phases 1-4 and failure states 5-11): one table that the simulator's
ground truth and the classic estimator share. Pure Python; importing it needs nothing else."""

from __future__ import annotations

#: State number -> name. 0 is "unknown" (an estimator could not judge the frame).
STATES: dict[int, str] = {
    1: "insert feet",
    2: "over the knees",
    3: "pull up left",
    4: "pull up right",
    5: "left foot snagged",
    6: "right foot snagged",
    7: "left leg missed",
    8: "right leg missed",
    9: "both legs in left",
    10: "both legs in right",
    11: "caught at knee",
}
UNKNOWN = 0
SUCCESS_STATES: tuple[int, ...] = (1, 2, 3, 4)
FAILURE_STATES: tuple[int, ...] = (5, 6, 7, 8, 9, 10, 11)
#: The success phase in which each failure state is entered.
FAILURE_PHASE: dict[int, int] = {5: 1, 6: 1, 7: 1, 8: 1, 9: 1, 10: 1, 11: 2}


def state_name(state: int) -> str:
    """The name of ``state`` (``"unknown"`` for 0)."""
    if state == UNKNOWN:
        return "unknown"
    if state not in STATES:
        raise ValueError(f"unknown dressing state {state!r}; known: 0 (unknown) and {sorted(STATES)}")
    return STATES[state]
