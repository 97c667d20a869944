"""Speech: offline recognition of the fixed vocabulary (pocketsphinx) and the robot's voice (espeak-ng).

**Recognition** (:class:`Recognizer`). pocketsphinx from PyPI with the US English acoustic model and dictionary
that ship inside the package. Three decoders read every utterance:

1. a JSGF grammar of exactly one vocabulary word (:data:`~cml.classic.arm_dressing.hri.VOCABULARY`), which
   always answers with its best vocabulary word or nothing;
2. a free phone loop (the package's phone language model), the best any sound can score;
3. the **garbage model**: a JSGF grammar of one word that is either a vocabulary word or a filler word
   (:data:`FILLER_WORDS`: words that sound like a command, "water", "town", "light", "yet", "cup", ..., and common
   English words, with their pronunciations from the package's dictionary).

These are the usual two tests of out-of-vocabulary rejection. The confidence is the acoustic log-likelihood ratio
of 1 against 2 per speech frame, ``(A_grammar - A_phones) / frames`` (utterance verification; <= 0, nearer 0 when
the word explains the sound as well as free phones do); it catches sounds that no command explains. In 3 the
fillers compete with the commands in one search, so a word that sounds like a command but is nearer a filler ends
on the filler (without them the grammar can only answer with its nearest command: "water" was "forward", "town"
"down"). Filler words pronounced like a command ("write", "know", "foreword") are left out: no acoustic test can
tell them apart. An utterance is **refused** (:class:`Refusal`, never a motion) when it is too quiet, when 1 finds
no word, when 3's best word is a filler, or when the confidence is below :attr:`SpeechConfig.min_confidence`. So
"banana", a cough or white noise gives a refusal naming why, not the nearest command; a word one phone from a
command can still pass as it (the rates are in ``docs/arm_dressing.md``).

The front end applies vocal-tract-length normalisation (``warp_type=inverse_linear``, factor
:attr:`SpeechConfig.warp`): the espeak-ng voice's formants sit higher than the model's training speakers'
(speaker adaptation by one warp factor, chosen on synthesized vocabulary words at several rates; see
``docs/arm_dressing.md``). A phone insertion penalty (``pip``) of 3 stops the grammar from preferring the
shortest word ("no") on a poorly matched sound.

**Voice** (:class:`Voice`). The ``espeak-ng`` program (the Debian package ``make setup`` installs) writes a WAV
(22.05 kHz), read back and resampled to the recognizer's 16 kHz; :meth:`Voice.say` is the robot's spoken feedback
(start, end, error), returning the audio it made.

Both raise :class:`SpeechUnavailable` (a :class:`~cml.errors.UserError`) naming what is missing when the package or
the program is not installed.
"""

from __future__ import annotations

import io
import math
import shutil
import subprocess
import tempfile
import wave
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cml.classic.arm_dressing.hri import VOCABULARY
from cml.errors import UserError

__all__ = ["FILLER_WORDS", "HELD_OUT_WORDS", "SAMPLE_RATE_HZ", "Recognition", "Recognizer", "Refusal", "SpeechConfig",
           "SpeechUnavailable", "Voice"]

SAMPLE_RATE_HZ = 16000
#: The robot's voice: espeak-ng's US English with its ``f2`` variant.
DEFAULT_VOICE = "en-us+f2"

#: The garbage model's words: for each command, words that differ from it by about one phone, then common words
#: a user may say to the robot or around it. Chosen by hand from pocketsphinx's dictionary, and disjoint from the
#: held-out words the tests and ``cml-eval-arm-dressing`` measure rejection on. Five first choices are left out
#: because the grammar heard espeak-ng's commands as them at 140-190 wpm: "low", "pup" and "hello" ("up"),
#: "lift" ("left"), "bright" ("right").
FILLER_WORDS: tuple[str, ...] = (
    # yes, no, up, down
    "yet", "less", "mess", "guess", "yeah", "go", "snow", "so", "show", "new", "cup", "top", "hop",
    "town", "gown", "crown", "dawn", "done",
    # left, right, forward, backward
    "loft", "lest", "leaf", "light", "night", "fight", "white", "water", "order", "for", "border",
    "coward", "back", "black", "awkward", "bat",
    # common words
    "the", "a", "and", "it", "is", "what", "hi", "okay", "please", "thanks", "stop", "wait", "help",
    "one", "two", "three", "hand", "arm", "sleeve", "jacket", "coffee", "apple", "maybe", "good", "time",
    "robot", "sorry", "there", "here", "this", "that", "where", "how", "when", "again",
)  # fmt: skip

#: Words that must be refused, kept out of :data:`FILLER_WORDS` and of every choice of the recognizer's settings:
#: the out-of-vocabulary rejection is measured on them (tests, ``cml-eval-arm-dressing``). Keyed by the command
#: they sound like ("" for none). Exact homophones of a command ("write", "know") are not among them.
HELD_OUT_WORDS: dict[str, tuple[str, ...]] = {
    "yes": ("chess", "bless", "yell", "nest"),
    "no": ("toe", "row", "slow", "grow", "though", "now"),
    "up": ("pop", "cut", "pub", "puck", "cop"),
    "down": ("brown", "noun", "round", "drown"),
    "left": ("laughed", "lent", "theft", "deft"),
    "right": ("kite", "bite", "ride", "wrote", "rice"),
    "forward": ("daughter", "award", "reward", "toward", "ford"),
    "backward": ("backyard", "bacon", "haggard", "backpack", "packard"),
    "": ("table", "window", "music", "seven", "purple", "garden", "pencil", "morning", "doctor", "button"),
}


class SpeechUnavailable(UserError):
    """The recognizer package or the speech program is missing."""


class Refusal(UserError):
    """An utterance that is not confidently one vocabulary word; nothing moves."""


@dataclass(frozen=True)
class Recognition:
    """One accepted utterance.

    Attributes:
        word: the vocabulary word.
        confidence: per-frame log-likelihood ratio against the free phone loop (<= 0; higher is surer).
        frames: speech frames (10 ms) the word spans.
    """

    word: str
    confidence: float
    frames: int


@dataclass(frozen=True)
class SpeechConfig:
    """Recognizer settings.

    Attributes:
        vocabulary: the command words.
        fillers: the garbage model's words.
        min_confidence: refuse below this per-frame log-likelihood ratio.
        min_rms: refuse utterances quieter than this (int16 units).
        warp: the VTLN warp factor (1 = none).
        pip: phone insertion penalty.
    """

    vocabulary: tuple[str, ...] = VOCABULARY
    fillers: tuple[str, ...] = FILLER_WORDS
    min_confidence: float = -7.0
    min_rms: float = 100.0
    warp: float = 1.25
    pip: float = 3.0
    extra: dict[str, object] = field(default_factory=dict)


def _pocketsphinx():  # type: ignore[no-untyped-def]
    try:
        import pocketsphinx
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise SpeechUnavailable(
            f"speech recognition needs the pocketsphinx package ({e}); run `make setup` or `pip install pocketsphinx`"
        ) from e
    return pocketsphinx


class Recognizer:
    """The fixed-vocabulary recognizer with rejection (see the module docstring)."""

    def __init__(self, config: SpeechConfig | None = None) -> None:
        ps = _pocketsphinx()
        self.config = cfg = config or SpeechConfig()
        model = Path(ps.get_model_path()) / "en-us"
        prons: dict[str, list[str]] = {}
        with open(model / "cmudict-en-us.dict", encoding="utf-8") as f:
            wanted = set(cfg.vocabulary) | set(cfg.fillers)
            for line in f:
                word, *phones = line.split()
                base = word.split("(")[0]
                if base in wanted:
                    prons.setdefault(base, []).append(" ".join(phones))
        unknown = [w for w in cfg.vocabulary if w not in prons]
        if unknown:
            raise UserError(f"vocabulary words {unknown} are not in pocketsphinx's dictionary")
        commands = {p for w in cfg.vocabulary for p in prons[w]}
        #: the filler words used: in the dictionary, not a command, no pronunciation equal to a command's
        self.fillers = tuple(w for w in dict.fromkeys(cfg.fillers)
                             if w in prons and w not in cfg.vocabulary and not commands & set(prons[w]))  # fmt: skip
        entries = [(w if i == 0 else f"{w}({i + 1})", p) for w in (*cfg.vocabulary, *self.fillers)
                   for i, p in enumerate(prons[w])]  # fmt: skip
        common = {"hmm": str(model / "en-us"), "loglevel": "FATAL", "warp_type": "inverse_linear",
                  "warp_params": f"{cfg.warp:g}", **cfg.extra}  # fmt: skip
        with tempfile.TemporaryDirectory() as tmp:
            dic = Path(tmp) / "words.dict"
            dic.write_text("".join(f"{w} {p}\n" for w, p in entries))

            command = f"<command> = {' | '.join(cfg.vocabulary)};"

            def grammar(name: str, rules: list[str]):  # type: ignore[no-untyped-def]
                gram = Path(tmp) / f"{name}.gram"
                gram.write_text(f"#JSGF V1.0;\ngrammar {name};\n" + "\n".join(rules) + "\n")
                return ps.Decoder(dict=str(dic), jsgf=str(gram), pip=cfg.pip, **common)

            self._grammar = grammar("commands", ["public " + command])
            self._garbage = (grammar("garbage", ["public <utterance> = <command> | <filler>;", command,
                                                 f"<filler> = {' | '.join(self.fillers)};"])
                             if self.fillers else None)  # fmt: skip
        self._phones = ps.Decoder(allphone=str(model / "en-us-phone.lm.bin"), lw=2.0, **common)

    @staticmethod
    def _decode(decoder, pcm: np.ndarray) -> tuple[str | None, float, int]:  # type: ignore[no-untyped-def]
        """``(hypothesis or None, acoustic log score, speech frames)`` of one utterance."""
        decoder.start_utt()
        decoder.process_raw(pcm.tobytes(), full_utt=True)
        decoder.end_utt()
        hyp = decoder.hyp()
        score, speech = 0.0, 0
        for s in decoder.seg():
            score += math.log(max(float(s.ascore), 1e-300))
            if s.word not in ("<sil>", "<s>", "</s>", "SIL", "[NOISE]", "+NSN+", "+SPN+", "(NULL)"):
                speech += s.end_frame - s.start_frame + 1
        return (hyp.hypstr if hyp is not None and hyp.hypstr else None), score, speech

    def score(self, pcm_16k: np.ndarray) -> tuple[str | None, float, int]:
        """``(commands grammar's word or None, confidence, word frames)`` without the accept/refuse decision."""
        pcm = np.asarray(pcm_16k)
        if pcm.ndim != 1 or pcm.dtype != np.int16:
            raise UserError(f"audio must be 1-D int16 samples at {SAMPLE_RATE_HZ} Hz, got {pcm.dtype} {pcm.shape}")
        word, a_gram, frames = self._decode(self._grammar, pcm)
        if word is None or frames == 0:
            return None, -math.inf, 0
        _, a_phone, _ = self._decode(self._phones, pcm)
        return word, (a_gram - a_phone) / frames, frames

    def recognize(self, pcm_16k: np.ndarray) -> Recognition:
        """The vocabulary word in ``pcm_16k`` (1-D int16 at 16 kHz).

        Raises:
            Refusal: too quiet, no word found, a filler word, or a confidence below
                :attr:`SpeechConfig.min_confidence`.
        """
        pcm = np.asarray(pcm_16k)
        rms = float(np.sqrt(np.mean(pcm.astype(np.float64) ** 2))) if pcm.size else 0.0
        if rms < self.config.min_rms:
            raise Refusal(f"utterance too quiet (RMS {rms:.0f} < {self.config.min_rms:.0f}): nothing heard")
        word, conf, frames = self.score(pcm)
        if word is None:
            raise Refusal("no vocabulary word heard")
        other = self._decode(self._garbage, pcm)[0] if self._garbage is not None else word
        if other not in self.config.vocabulary:
            raise Refusal(f"heard {other!r}, which is not a command word")
        if conf < self.config.min_confidence:
            raise Refusal(f"not sure it was {word!r} (confidence {conf:.2f} < {self.config.min_confidence}): say again")
        return Recognition(word, conf, frames)


def _espeak() -> str:
    exe = shutil.which("espeak-ng")
    if exe is None:
        raise SpeechUnavailable(
            "speech output needs the espeak-ng program; run `make setup` (apt-get install espeak-ng)"
        )
    return exe


def resample_to_16k(samples: np.ndarray, rate_hz: int) -> np.ndarray:
    """1-D int16 ``samples`` at ``rate_hz`` -> 1-D int16 at 16 kHz (polyphase, anti-aliased)."""
    from scipy.signal import resample_poly

    g = math.gcd(SAMPLE_RATE_HZ, int(rate_hz))
    y = resample_poly(np.asarray(samples, np.float64), SAMPLE_RATE_HZ // g, int(rate_hz) // g)
    return np.clip(np.round(y), -32768, 32767).astype(np.int16)


class Voice:
    """espeak-ng's voice as 16 kHz audio.

    Args:
        voice: espeak-ng voice name.
        pad_s: silence added before and after each utterance (an utterance as a microphone records it).
    """

    def __init__(self, voice: str = DEFAULT_VOICE, pad_s: float = 0.3) -> None:
        self.exe = _espeak()
        self.voice = voice
        self.pad_s = pad_s
        self.said: list[str] = []

    def synthesize(self, text: str, rate_wpm: int = 160, wav_path: Path | None = None) -> np.ndarray:
        """``text`` spoken at ``rate_wpm`` words per minute: 1-D int16 at 16 kHz (also written to ``wav_path``)."""
        if not isinstance(text, str) or not text.strip():
            raise UserError(f"nothing to say: {text!r}")
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "say.wav"
            subprocess.run([self.exe, "-v", self.voice, "-s", str(int(rate_wpm)), "-w", str(path), "--", text],
                           check=True, capture_output=True)  # fmt: skip
            raw = path.read_bytes()
        with wave.open(io.BytesIO(raw)) as w:
            rate = w.getframerate()
            x = np.frombuffer(w.readframes(w.getnframes()), np.int16)
        pad = np.zeros(int(self.pad_s * SAMPLE_RATE_HZ), np.int16)
        pcm = np.concatenate([pad, resample_to_16k(x, rate), pad])
        if wav_path is not None:
            with wave.open(str(wav_path), "wb") as w:
                w.setnchannels(1)
                w.setsampwidth(2)
                w.setframerate(SAMPLE_RATE_HZ)
                w.writeframes(pcm.tobytes())
        return pcm

    def say(self, text: str) -> np.ndarray:
        """The robot's spoken feedback: synthesize ``text`` (kept in :attr:`said`) and return its audio."""
        self.said.append(text)
        return self.synthesize(text)


def microphone(pcm: np.ndarray, snr_db: float, rng: np.random.Generator) -> np.ndarray:
    """``pcm`` as a microphone hears it: white noise at ``snr_db`` below the speech's power (the speech is the part
    louder than a tenth of the peak)."""
    x = np.asarray(pcm, np.float64)
    loud = np.abs(x) > 0.1 * max(float(np.abs(x).max()), 1.0)
    power = float(np.mean(x[loud] ** 2)) if loud.any() else 1.0
    y = x + rng.normal(0.0, math.sqrt(power / 10 ** (snr_db / 10)), len(x))
    return np.clip(np.round(y), -32768, 32767).astype(np.int16)
