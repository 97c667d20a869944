"""Voice corrections in the user's frame, the re-planning they trigger, and the robot asking a word back before it
moves (no motion without a recognized "yes")."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from cml.classic.arm_dressing.evaluate import MOCAP_STD_M, USER, Speech, default_setup, user_corrections
from cml.classic.arm_dressing.hri import (
    CONFIRM_TIMEOUT_S,
    MOTION_WORDS,
    STEP_M,
    VOCABULARY,
    CommandError,
    UserFrame,
    ask,
    confirmed_correction,
    correction,
)
from cml.classic.arm_dressing.planner import plan_dressing
from cml.classic.arm_dressing.scene import POSES, arm_truth
from cml.classic.arm_dressing.sensors import noisy_joints
from cml.classic.arm_dressing.speech import Recognition, Refusal
from tests.test_arm_dressing_planner import reachable_joints


def test_up_moves_the_target_three_centimetres_up_whatever_way_the_user_faces() -> None:
    for yaw in (0.0, 1.0, -math.pi / 2):
        np.testing.assert_allclose(correction("up", UserFrame.facing(yaw)), [0, 0, STEP_M], atol=1e-12)
    base = plan_dressing(reachable_joints())
    moved = plan_dressing(reachable_joints(), correction_m=correction("up", UserFrame.facing(-math.pi / 2)))
    # The end effector's target (the start) goes 0.03 m up, the hand part of the path with it.
    np.testing.assert_allclose(moved.waypoints_m[0] - base.waypoints_m[0], [0, 0, 0.03], atol=1e-12)
    for name in ("hand", "wrist"):
        assert np.linalg.norm(moved.axis_m - (base.key_points[name] + [0, 0, 0.03]), axis=1).min() < 1e-12


def test_left_and_forward_are_the_users_not_the_robots() -> None:
    # The mannequin faces -y, so its left is +x and its forward is -y.
    user = UserFrame.facing(-math.pi / 2)
    np.testing.assert_allclose(correction("left", user), [STEP_M, 0, 0], atol=1e-12)
    np.testing.assert_allclose(correction("right", user), [-STEP_M, 0, 0], atol=1e-12)
    np.testing.assert_allclose(correction("forward", user), [0, -STEP_M, 0], atol=1e-12)
    np.testing.assert_allclose(correction("backward", user), [0, STEP_M, 0], atol=1e-12)
    np.testing.assert_allclose(correction("down", user), [0, 0, -STEP_M], atol=1e-12)


@pytest.mark.parametrize("word", ["banana", "", "stop", "UPP", "yes", "no"])
def test_other_words_move_nothing(word: str) -> None:
    with pytest.raises(CommandError):
        correction(word, UserFrame.facing(0.0))


def test_vocabulary_is_the_papers() -> None:
    assert set(VOCABULARY) == {"yes", "no", "up", "down", "left", "right", "forward", "backward"}


def test_ask_back_turns_a_motion_word_into_a_question() -> None:
    assert ask("up") == "up?"
    for word in ("yes", "no", "banana"):
        with pytest.raises(CommandError):
            ask(word)


def test_only_a_yes_in_time_moves_the_target() -> None:
    user = UserFrame.facing(-math.pi / 2)
    np.testing.assert_allclose(confirmed_correction("left", "yes", 1.2, user), correction("left", user))
    # "no", a refused answer (None), another word, an answer too late or never timed: nothing moves.
    for answer, waited_s in (("no", 1.0), (None, 1.0), ("left", 1.0), ("up", 1.0), ("yes", CONFIRM_TIMEOUT_S + 0.1),
                             ("yes", math.nan), ("yes", -1.0)):  # fmt: skip
        np.testing.assert_array_equal(confirmed_correction("left", answer, waited_s, user), np.zeros(3))
    with pytest.raises(CommandError):
        confirmed_correction("yes", "yes", 1.0, user)


class _Voice:
    """A voice that remembers what it was asked to say (the audio is a plain tone-free block)."""

    def __init__(self) -> None:
        self.last = ""
        self.said: list[str] = []

    def synthesize(self, text: str, rate_wpm: int = 160) -> np.ndarray:
        self.last = text
        return np.full(16000, 2000, np.int16)

    def say(self, text: str) -> np.ndarray:
        self.said.append(text)
        return self.synthesize(text)


class _Recognizer:
    """Hears what the user last said through ``hear`` (a word, or None for a refusal)."""

    def __init__(self, voice: _Voice, hear: Callable[[str], str | None]) -> None:
        self.voice, self.hear = voice, hear

    def recognize(self, pcm: np.ndarray) -> Recognition:
        word = self.hear(self.voice.last)
        if word is None:
            raise Refusal("not heard")
        return Recognition(word, -1.0, 50)


class _Speech(Speech):
    def __init__(self, hear: Callable[[str], str | None]) -> None:  # no espeak-ng or pocketsphinx needed
        self.voice = _Voice()  # type: ignore[assignment]
        self.recognizer = _Recognizer(self.voice, hear)  # type: ignore[assignment]


def _corrections(hear: Callable[[str], str | None]) -> tuple[np.ndarray, list[dict[str, object]], _Speech]:
    setup = default_setup()
    truth = arm_truth(POSES[0], setup.scene.mannequin)
    est = noisy_joints(truth, MOCAP_STD_M, np.random.default_rng(4))
    speech = _Speech(hear)
    corr, _, log = user_corrections(setup, truth, est, speech, np.random.default_rng(0))
    return corr, log, speech


def test_the_loop_moves_the_target_on_confirmed_words() -> None:
    # Control: everything heard right, so the user's corrections are asked back, confirmed and applied.
    corr, log, speech = _corrections(lambda said: said)
    motions = [e for e in log if e["said"] in MOTION_WORDS]
    assert motions and all(e["moved"] for e in motions)
    assert speech.voice.said == [f"{e['said']}?" for e in motions]
    np.testing.assert_allclose(corr, sum(correction(str(e["said"]), USER) for e in motions), atol=1e-12)


def test_a_misheard_command_never_moves_the_target() -> None:
    turn = dict(zip(MOTION_WORDS, MOTION_WORDS[1:] + MOTION_WORDS[:1], strict=True))
    # Every motion word heard as another one; the user hears the wrong question and says "no" (heard right).
    corr, log, speech = _corrections(lambda said: turn.get(said, said))
    assert [e["answered"] for e in log if "asked" in e] == ["no"] * (len(log) - 1)
    np.testing.assert_array_equal(corr, np.zeros(3))
    # Heard right but no answer is understood (refused): still nothing moves.
    corr, log, _ = _corrections(lambda said: said if said in MOTION_WORDS else None)
    assert any("asked" in e for e in log) and not any(e.get("moved") for e in log)
    np.testing.assert_array_equal(corr, np.zeros(3))
