"""Speech is real: espeak-ng speaks every vocabulary word, pocketsphinx recognizes it; noise and unknown words are
refused and never move the arm.

Out-of-vocabulary rejection is measured on :data:`~cml.classic.arm_dressing.speech.HELD_OUT_WORDS` (48 words, 96
utterances at two rates: near-homophones of every command and unrelated words), which share no word with the
recognizer's filler list or the words its settings were chosen on; the refusal tests on near-homophones of the
tuning kind use :data:`~cml.classic.arm_dressing.speech.TUNING_WORDS` and fillers. The second held-out set
(:data:`~cml.classic.arm_dressing.speech.NEIGHBOUR_WORDS`) is only checked to be the mechanical draw it claims to be:
its rejection figure is measured once, by ``cml-eval-arm-dressing``."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from cml.classic.arm_dressing.hri import VOCABULARY, UserFrame, correction
from cml.classic.arm_dressing.planner import plan_dressing
from tests.test_arm_dressing_planner import reachable_joints

pytest.importorskip("pocketsphinx", reason="pocketsphinx is not installed (make setup installs it)")
if shutil.which("espeak-ng") is None:
    pytest.skip("espeak-ng is not installed (make setup installs the Debian package)", allow_module_level=True)

from cml.classic.arm_dressing.speech import (  # noqa: E402
    FILLER_WORDS,
    HELD_OUT_WORDS,
    NEIGHBOUR_WORDS,
    TUNING_WORDS,
    Recognizer,
    Refusal,
    Voice,
    homophones,
    microphone,
    neighbour_held_out,
    phone_edits,
    pronunciations,
)

RATES_WPM = (140, 190)
SNR_DB = 40.0


@pytest.fixture(scope="module")
def recognizer() -> Recognizer:
    return Recognizer()


@pytest.fixture(scope="module")
def voice() -> Voice:
    return Voice()


def heard(recognizer: Recognizer, pcm: np.ndarray) -> str | None:
    try:
        return recognizer.recognize(pcm).word
    except Refusal:
        return None


def test_every_word_at_two_speaking_rates_is_recognized(recognizer: Recognizer, voice: Voice) -> None:
    rng = np.random.default_rng(0)
    trials = [(w, r, heard(recognizer, microphone(voice.synthesize(w, r), SNR_DB, rng)))
              for w in VOCABULARY for r in RATES_WPM for _ in range(3)]  # fmt: skip
    right = sum(w == h for w, _, h in trials)
    wrong_motion = [(w, r, h) for w, r, h in trials if h is not None and h != w]
    assert right / len(trials) >= 0.95, [t for t in trials if t[0] != t[2]]
    # A misheard word may be refused, but must not become a different motion word.
    assert not [t for t in wrong_motion if t[2] not in ("yes", "no")], wrong_motion


def test_the_held_out_words_share_nothing_with_the_fillers_or_the_vocabulary(recognizer: Recognizer) -> None:
    held = {w for ws in HELD_OUT_WORDS.values() for w in ws}
    assert not held & set(FILLER_WORDS) and not held & set(VOCABULARY)
    assert set(recognizer.fillers) <= set(FILLER_WORDS) and not set(recognizer.fillers) & set(VOCABULARY)
    assert {k for k in HELD_OUT_WORDS if k} == set(VOCABULARY)  # near-homophones of every command


def test_held_out_unknown_words_are_refused(recognizer: Recognizer, voice: Voice) -> None:
    rng = np.random.default_rng(5)
    trials = [(like, w, r, heard(recognizer, microphone(voice.synthesize(w, r), SNR_DB, rng)))
              for like, ws in HELD_OUT_WORDS.items() for w in ws for r in RATES_WPM]  # fmt: skip
    accepted = [t for t in trials if t[3] is not None]
    # Words that sound like no command are always refused.
    assert not [t for t in accepted if not t[0]], accepted
    # All held-out words: at least three in four utterances refused. In speech_check the recognizer refused 84 of 96
    # (20 of 20 unrelated, 64 of 76 near-homophones), 75 without the open-vocabulary decoder; the near-homophones
    # still taken for a command are listed in docs/arm_dressing.md (asked back, none moved the arm).
    assert 1 - len(accepted) / len(trials) >= 0.75, accepted


def test_near_homophones_of_the_tuning_kind_are_refused(recognizer: Recognizer, voice: Voice) -> None:
    # Words the grammar alone takes for a command ("low", "hello" -> up/left/no, "lift" -> left, "for" -> forward).
    rng = np.random.default_rng(11)
    for word in ("low", "hello", "lift", "for"):
        assert word in TUNING_WORDS or word in FILLER_WORDS
        for rate in RATES_WPM:
            h = recognizer.analyse(microphone(voice.synthesize(word, rate), SNR_DB, rng))
            assert h.word is not None and not h.accepted, (word, rate, h)
            with pytest.raises(Refusal):
                recognizer.recognize(microphone(voice.synthesize(word, rate), SNR_DB, rng))
            if word == "for":  # passes the ratio and the garbage grammar; the open vocabulary hears another word
                assert "open" in h.refused_by, h


def test_homophones_are_decided_by_the_dictionarys_phone_strings(recognizer: Recognizer) -> None:
    assert {w for w, c in recognizer.homophones.items() if c == "right"} >= {"write", "rite", "wright"}
    assert recognizer.homophones["know"] == "no" and recognizer.homophones["foreword"] == "forward"
    assert "ride" not in recognizer.homophones and "now" not in recognizer.homophones
    # The open-vocabulary answer counts for a command only as that one word or one pronounced exactly like it.
    assert recognizer.same_word("write", "right") and recognizer.same_word("right", "right")
    for heard in ("ride", "rice", "back ward", "right right", None, ""):
        assert not recognizer.same_word(heard, "right" if heard != "back ward" else "backward")
    assert homophones(("up",), {"up": ("AH P",), "upp": ("AH P",), "pup": ("P AH P",)}) == {"upp": "up"}


def test_phone_edits() -> None:
    assert phone_edits("R AY T".split(), "R AY D".split()) == 1
    assert phone_edits("AH P".split(), "P AH P".split()) == 1
    assert phone_edits("L EH F T".split(), "L IH F".split()) == 2
    assert phone_edits([], "N OW".split()) == 2


@pytest.mark.slow
def test_the_second_held_out_set_is_the_mechanical_draw() -> None:
    prons = pronunciations()
    assert neighbour_held_out(prons=prons) == NEIGHBOUR_WORDS
    other = set(FILLER_WORDS) | set(TUNING_WORDS) | {w for ws in HELD_OUT_WORDS.values() for w in ws}
    for command, words in NEIGHBOUR_WORDS.items():
        for w in words:
            assert w not in other and w not in VOCABULARY and w not in homophones(VOCABULARY, prons)
            assert min(phone_edits(p.split(), q.split()) for p in prons[w] for q in prons[command]) == 1


def test_noise_and_silence_are_refused(recognizer: Recognizer) -> None:
    rng = np.random.default_rng(3)
    for pcm in (rng.normal(0, 3000, 24000), rng.normal(0, 300, 24000), np.zeros(24000)):
        with pytest.raises(Refusal):
            recognizer.recognize(np.clip(pcm, -32768, 32767).astype(np.int16))


def test_a_spoken_up_moves_the_plan_three_centimetres_up(recognizer: Recognizer, voice: Voice) -> None:
    word = recognizer.recognize(microphone(voice.synthesize("up", 160), SNR_DB, np.random.default_rng(9))).word
    assert word == "up"
    user = UserFrame.facing(-math.pi / 2)
    base = plan_dressing(reachable_joints())
    moved = plan_dressing(reachable_joints(), correction_m=correction(word, user))
    # The end effector's target (the start) goes 0.03 m up, the hand part of the path with it.
    np.testing.assert_allclose(moved.waypoints_m[0] - base.waypoints_m[0], [0, 0, 0.03], atol=1e-12)
    for name in ("hand", "wrist"):
        assert np.linalg.norm(moved.axis_m - (base.key_points[name] + [0, 0, 0.03]), axis=1).min() < 1e-12


def test_the_voice_writes_a_16_khz_wav(voice: Voice, tmp_path) -> None:  # type: ignore[no-untyped-def]
    import wave

    path = tmp_path / "start.wav"
    pcm = voice.synthesize("Starting to dress your arm", wav_path=path)
    with wave.open(str(path)) as w:
        assert w.getframerate() == 16000 and w.getnframes() == len(pcm)
    assert len(pcm) > 16000 and np.abs(pcm).max() > 1000
