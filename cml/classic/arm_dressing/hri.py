"""Voice corrections: the fixed vocabulary and what each word does, in the user's frame.

The vocabulary is the paper's: ``yes``, ``no`` (confirm / refuse), and ``up``, ``down``, ``left``, ``right``,
``forward``, ``backward``, each moving the end effector :data:`STEP_M` (0.03 m) in the **user's** frame: ``up``
is away from the floor, ``left`` is the user's left, ``forward`` is the way the user faces. The dressing path
is then re-planned with the accumulated correction (:func:`cml.classic.arm_dressing.planner.plan_dressing`'s
``correction_m``).

Any other word is refused (:class:`CommandError`); nothing moves on a word outside the vocabulary.

**Asking back.** A recognized motion word is not executed at once: the robot speaks it back as a question
(:func:`ask`, "up?") and moves only when the answer it recognizes is ``yes`` within :data:`CONFIRM_TIMEOUT_S`
(:func:`confirmed_correction`, the one place a heard word becomes a motion). "no", a refused answer, any other word
or no answer in time cancel it. A word misheard as a command (a near-homophone, noise) then moves the arm only if
the user also says "yes" to the wrong echo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cml.errors import UserError

__all__ = ["CONFIRM_TIMEOUT_S", "CONFIRM_WORDS", "MOTION_WORDS", "STEP_M", "VOCABULARY", "CommandError", "UserFrame",
           "ask", "confirmed_correction", "correction"]

STEP_M = 0.03
MOTION_WORDS: tuple[str, ...] = ("up", "down", "left", "right", "forward", "backward")
CONFIRM_WORDS: tuple[str, ...] = ("yes", "no")
VOCABULARY: tuple[str, ...] = CONFIRM_WORDS + MOTION_WORDS
#: How long the robot waits for the answer to its question, from the end of the question (seconds).
CONFIRM_TIMEOUT_S = 5.0


class CommandError(UserError):
    """A word that is not a command (or a motion asked of a confirmation word); nothing moves."""


@dataclass(frozen=True)
class UserFrame:
    """The user's axes in world coordinates: ``forward`` (the way they face), ``left``, ``up``; orthonormal.

    Build it with :meth:`facing` from the direction the user faces.
    """

    forward: np.ndarray
    left: np.ndarray
    up: np.ndarray

    @classmethod
    def facing(cls, yaw_rad: float) -> UserFrame:
        """A standing or seated user facing ``(cos yaw, sin yaw, 0)`` in the world, ``up`` = world ``z``."""
        if not math.isfinite(yaw_rad):
            raise UserError(f"user yaw must be finite, got {yaw_rad}")
        f = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        return cls(f, np.cross(up, f), up)

    def axis(self, word: str) -> np.ndarray:
        """(3,) world unit vector of a motion word."""
        table = {"up": self.up, "down": -self.up, "left": self.left, "right": -self.left,
                 "forward": self.forward, "backward": -self.forward}  # fmt: skip
        return np.asarray(table[word], np.float64)


def correction(word: str, frame: UserFrame, step_m: float = STEP_M) -> np.ndarray:
    """(3,) world offset of one motion word: ``step_m`` along its axis of the user's frame.

    Raises:
        CommandError: for a word outside :data:`MOTION_WORDS` (``yes``/``no`` move nothing and are refused here
            too: they are answers, not motions).
    """
    w = word.strip().lower() if isinstance(word, str) else word
    if w not in MOTION_WORDS:
        kind = "an answer, not a motion" if w in CONFIRM_WORDS else "not in the vocabulary"
        raise CommandError(f"{word!r} is {kind}; motion words: {', '.join(MOTION_WORDS)}")
    return step_m * frame.axis(str(w))


def ask(word: str) -> str:
    """What the robot says back before it moves on the motion word ``word``: the word as a question (``"up?"``).

    Raises:
        CommandError: for a word outside :data:`MOTION_WORDS` (there is nothing to confirm).
    """
    if word not in MOTION_WORDS:
        raise CommandError(f"{word!r} is not a motion word; motion words: {', '.join(MOTION_WORDS)}")
    return f"{word}?"


def confirmed_correction(word: str, answer: str | None, waited_s: float, frame: UserFrame, step_m: float = STEP_M,
                         timeout_s: float = CONFIRM_TIMEOUT_S) -> np.ndarray:  # fmt: skip
    """(3,) world offset of the motion word ``word`` once the robot has asked it back (:func:`ask`): the word's
    :func:`correction` when the recognized ``answer`` is ``"yes"`` and came within ``timeout_s`` of the question
    (``waited_s``, to the end of the answer), else zero (``"no"``, a refusal (``None``), another word or too late
    cancel the motion).

    Raises:
        CommandError: for a ``word`` outside :data:`MOTION_WORDS`.
    """
    step = correction(word, frame, step_m)
    if answer != "yes" or not math.isfinite(waited_s) or not 0.0 <= waited_s <= timeout_s:
        return np.zeros(3)
    return step
