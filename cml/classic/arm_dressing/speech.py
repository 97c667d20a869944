"""Speech: offline recognition of the fixed vocabulary (pocketsphinx) and the robot's voice (espeak-ng).

**Recognition** (:class:`Recognizer`). pocketsphinx from PyPI with the US English acoustic model, dictionary and
language model that ship inside the package. Four decoders read every utterance:

1. a JSGF grammar of exactly one vocabulary word (:data:`~cml.classic.arm_dressing.hri.VOCABULARY`), which
   always answers with its best vocabulary word or nothing;
2. a free phone loop (the package's phone language model), the best any sound can score;
3. the **garbage model**: a JSGF grammar of one word that is either a vocabulary word or a filler word
   (:data:`FILLER_WORDS`: words that sound like a command, "water", "town", "light", "yet", "cup", ..., and common
   English words, with their pronunciations from the package's dictionary);
4. the **open-vocabulary decoder**: every word of the package's dictionary that its general English language model
   knows (72,544 words), each with its unigram probability from that model, the commands' raised by
   :attr:`SpeechConfig.command_bonus_log10` (a prior that a user talking to the robot says a command), and a word
   insertion penalty that makes one word the answer.

The confidence is the acoustic log-likelihood ratio of 1 against 2 per speech frame, ``(A_grammar - A_phones) /
frames`` (utterance verification; <= 0, nearer 0 when the word explains the sound as well as free phones do); it
catches sounds that no command explains. In 3 the fillers compete with the commands in one search, so a word that
sounds like a command but is nearer a filler ends on the filler (without them the grammar can only answer with its
nearest command: "water" was "forward", "town" "down"). 4 does the same with the whole dictionary instead of a
hand-picked list: its answer must be the grammar's command or a word the dictionary pronounces exactly like it
(:func:`homophones`: "write" for "right", "know" for "no"; no acoustic test can tell those apart). An utterance is
**refused** (:class:`Refusal`, never a motion) when it is too quiet, when 1 finds no word, when 3's best word is a
filler, when the confidence is below :attr:`SpeechConfig.min_confidence`, or when 4 heard another word. So
"banana", a cough or white noise gives a refusal naming why, not the nearest command; a word one phone from a
command can still pass as it (the rates are in ``docs/arm_dressing.md``), which is why the robot asks back before
it moves (:func:`~cml.classic.arm_dressing.hri.confirmed_correction`).

The front end applies vocal-tract-length normalisation (``warp_type=inverse_linear``, factor
:attr:`SpeechConfig.warp`): the espeak-ng voice's formants sit higher than the model's training speakers'
(speaker adaptation by one warp factor, chosen on synthesized vocabulary words at several rates; see
``docs/arm_dressing.md``). A phone insertion penalty (``pip``) of 3 stops the grammar from preferring the
shortest word ("no") on a poorly matched sound.

**Word lists.** :data:`TUNING_WORDS` and :data:`FILLER_WORDS` are the words settings were chosen on;
:data:`HELD_OUT_WORDS` (chosen by hand) and :data:`NEIGHBOUR_WORDS` (drawn from the dictionary by
:func:`neighbour_held_out`) are only measured on.

**Voice** (:class:`Voice`). The ``espeak-ng`` program (the Debian package ``make setup`` installs) writes a WAV
(22.05 kHz), read back and resampled to the recognizer's 16 kHz; :meth:`Voice.say` is the robot's spoken feedback
(start, end, error, asking back), returning the audio it made.

Both raise :class:`SpeechUnavailable` (a :class:`~cml.errors.UserError`) naming what is missing when the package or
the program is not installed.
"""

from __future__ import annotations

import io
import math
import re
import shutil
import subprocess
import tempfile
import wave
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cml.classic.arm_dressing.hri import VOCABULARY
from cml.errors import UserError

__all__ = ["FILLER_WORDS", "HELD_OUT_WORDS", "LAYERS", "NEIGHBOUR_WORDS", "SAMPLE_RATE_HZ", "TUNING_WORDS", "Hearing",
           "Recognition", "Recognizer", "Refusal", "SpeechConfig", "SpeechUnavailable", "Voice", "homophones",
           "neighbour_held_out", "phone_edits", "pronunciations"]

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

#: Words the recognizer's settings were chosen on besides the vocabulary and :data:`FILLER_WORDS`: five fillers left
#: out of the garbage grammar because it took espeak-ng's commands for them ("low", "pup" and "hello" for "up",
#: "lift" for "left", "bright" for "right"), and "banana", which chose :attr:`SpeechConfig.min_confidence`.
#: :attr:`SpeechConfig.command_bonus_log10` was chosen on the vocabulary, :data:`FILLER_WORDS` and the five fillers.
TUNING_WORDS: tuple[str, ...] = ("low", "pup", "hello", "lift", "bright", "banana")

#: A second held-out set, drawn mechanically (:func:`neighbour_held_out` with its defaults): for each command, five
#: dictionary words (36 in all) whose pronunciation is one phone edit from the command's, excluding the commands,
#: their exact homophones, :data:`FILLER_WORDS`, :data:`TUNING_WORDS`, :data:`HELD_OUT_WORDS` and words pronounced
#: like one of these. Drawn after every setting was fixed and measured on once (``docs/arm_dressing.md``).
NEIGHBOUR_WORDS: dict[str, tuple[str, ...]] = {
    "yes": ("hesse", "kess", "tess", "wes", "yeh"),
    "no": ("na", "nie", "noaa", "nurr", "poe"),
    "up": ("hupp", "schupp", "ul", "ung", "upper"),
    "down": ("daane", "dauer", "dowd", "dowen", "downey"),
    "left": ("cleft", "leaped", "leff", "leffert", "tefft"),
    "right": ("reihl", "righty", "riter", "rites", "wry"),
    "forward": ("forwarder", "forwards", "forwood", "norward", "shoreward"),
    "backward": ("backwards",),  # the only word one phone from "backward" outside the other lists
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


#: The recognizer's tests, in the order :meth:`Recognizer.recognize` applies them (see :class:`Hearing`).
LAYERS: tuple[str, ...] = ("quiet", "grammar", "garbage", "ratio", "open")


@dataclass(frozen=True)
class Hearing:
    """What every decoder made of one utterance, and the verdict.

    Attributes:
        rms: the utterance's RMS (int16 units).
        word: the commands grammar's word (None: no word, or too quiet to decode).
        confidence: per-frame log-likelihood ratio against the phone loop (-inf without a word).
        frames: speech frames of the word.
        garbage: the garbage grammar's word (a command or a filler; None when not decoded).
        open: the open-vocabulary decoder's answer (words separated by spaces; None when not decoded).
        refused_by: the tests of :data:`LAYERS` that refuse it, each on its own (empty: accepted).
        reason: why the first of them refuses (empty when accepted).
    """

    rms: float
    word: str | None
    confidence: float
    frames: int
    garbage: str | None
    open: str | None
    refused_by: tuple[str, ...]
    reason: str

    @property
    def accepted(self) -> bool:
        return not self.refused_by


@dataclass(frozen=True)
class SpeechConfig:
    """Recognizer settings.

    Attributes:
        vocabulary: the command words.
        fillers: the garbage model's words.
        min_confidence: refuse below this per-frame log-likelihood ratio.
        min_rms: refuse utterances quieter than this (int16 units).
        warp: the VTLN warp factor (1 = none).
        pip: phone insertion penalty (commands and garbage grammars).
        open_vocabulary: run the open-vocabulary decoder (test 4 of the module docstring).
        command_bonus_log10: the commands' unigram probabilities in the open-vocabulary decoder are raised by this
            many decades over general English (then all renormalised). Chosen on the vocabulary,
            :data:`FILLER_WORDS` and :data:`TUNING_WORDS`: the smallest of 2, 3, 4, 5 that took every vocabulary
            utterance (96, two noise draws at 140 and 190 wpm) for its own word; at 2 and 3 it refused 7 and 1.
            Larger values refuse fewer near-homophones (at 5: 42 of the 148 filler and tuning utterances taken
            for a command by this decoder alone, at 4: 36, at 3: 28).
        open_wip: the open-vocabulary decoder's word insertion penalty (tiny, so that its answer is one word).
    """

    vocabulary: tuple[str, ...] = VOCABULARY
    fillers: tuple[str, ...] = FILLER_WORDS
    min_confidence: float = -7.0
    min_rms: float = 100.0
    warp: float = 1.25
    pip: float = 3.0
    open_vocabulary: bool = True
    command_bonus_log10: float = 4.0
    open_wip: float = 1e-8
    extra: dict[str, object] = field(default_factory=dict)


def _pocketsphinx():  # type: ignore[no-untyped-def]
    try:
        import pocketsphinx
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise SpeechUnavailable(
            f"speech recognition needs the pocketsphinx package ({e}); run `make setup` or `pip install pocketsphinx`"
        ) from e
    return pocketsphinx


def _model_dir() -> Path:
    return Path(_pocketsphinx().get_model_path()) / "en-us"


def pronunciations() -> dict[str, tuple[str, ...]]:
    """Every word of pocketsphinx's bundled dictionary -> its pronunciations (phone strings such as ``"R AY T"``)."""
    prons: dict[str, list[str]] = {}
    with open(_model_dir() / "cmudict-en-us.dict", encoding="utf-8") as f:
        for line in f:
            word, *phones = line.split()
            prons.setdefault(word.split("(")[0], []).append(" ".join(phones))
    return {w: tuple(p) for w, p in prons.items()}


def homophones(vocabulary: Sequence[str], prons: dict[str, tuple[str, ...]]) -> dict[str, str]:
    """Words outside ``vocabulary`` that ``prons`` pronounces exactly like one of its words -> that word
    (``"write"`` -> ``"right"``, ``"know"`` -> ``"no"``)."""
    by_phones = {p: w for w in vocabulary for p in prons.get(w, ())}
    return {w: by_phones[p] for w, ps in prons.items() if w not in vocabulary for p in ps if p in by_phones}


def phone_edits(a: Sequence[str], b: Sequence[str]) -> int:
    """Levenshtein distance between two phone sequences (insertions, deletions, substitutions of one phone)."""
    row = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        prev, row[0] = row[0], i
        for j, y in enumerate(b, 1):
            prev, row[j] = row[j], min(row[j] + 1, row[j - 1] + 1, prev + (x != y))
    return row[-1]


def neighbour_held_out(per_command: int = 5, seed: int = 0,
                       prons: dict[str, tuple[str, ...]] | None = None) -> dict[str, tuple[str, ...]]:  # fmt: skip
    """For each command, ``per_command`` words drawn with ``seed`` from the dictionary words (letters only) with a
    pronunciation one phone edit from one of the command's, leaving out the commands, their homophones,
    :data:`FILLER_WORDS`, :data:`TUNING_WORDS`, :data:`HELD_OUT_WORDS` and any word pronounced like one of these
    (``"tho"`` like ``"though"``). A word near two commands goes to the
    nearer (then the earlier in the vocabulary). Gives :data:`NEIGHBOUR_WORDS`."""
    prons = prons if prons is not None else pronunciations()
    homo = homophones(VOCABULARY, prons)
    used = set(VOCABULARY) | set(homo) | set(FILLER_WORDS) | set(TUNING_WORDS)
    used |= {w for ws in HELD_OUT_WORDS.values() for w in ws}
    sounds = {p for w in used for p in prons.get(w, ())}
    commands = {c: [p.split() for p in prons[c]] for c in VOCABULARY}
    near: dict[str, list[str]] = {c: [] for c in VOCABULARY}
    for w in sorted(prons):
        mine = [p.split() for p in prons[w]]
        if (w in used or not re.fullmatch("[a-z]+", w) or sounds & set(prons[w])
                or not any(abs(len(p) - len(q)) <= 1 for p in mine for qs in commands.values() for q in qs)):
            continue
        dist = {c: min(phone_edits(p, q) for p in mine for q in qs) for c, qs in commands.items()}
        best = min(VOCABULARY, key=lambda c: dist[c])
        if dist[best] == 1:
            near[best].append(w)
    rng = np.random.default_rng(seed)
    return {c: tuple(sorted(ws[i] for i in rng.choice(len(ws), min(per_command, len(ws)), replace=False)))
            for c, ws in near.items()}  # fmt: skip


class Recognizer:
    """The fixed-vocabulary recognizer with rejection (see the module docstring)."""

    def __init__(self, config: SpeechConfig | None = None) -> None:
        ps = _pocketsphinx()
        self.config = cfg = config or SpeechConfig()
        model = _model_dir()
        prons = pronunciations()
        unknown = [w for w in cfg.vocabulary if w not in prons]
        if unknown:
            raise UserError(f"vocabulary words {unknown} are not in pocketsphinx's dictionary")
        commands = {p for w in cfg.vocabulary for p in prons[w]}
        #: the filler words used: in the dictionary, not a command, no pronunciation equal to a command's
        self.fillers = tuple(w for w in dict.fromkeys(cfg.fillers)
                             if w in prons and w not in cfg.vocabulary and not commands & set(prons[w]))  # fmt: skip
        #: words the dictionary pronounces exactly like a command -> the command (test 4 takes them for it)
        self.homophones = homophones(cfg.vocabulary, prons)
        #: how many words the open-vocabulary decoder chooses from (0 without it)
        self.open_words = 0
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
            self._open = (self._open_decoder(ps, prons, Path(tmp) / "open.arpa", common)
                          if cfg.open_vocabulary else None)  # fmt: skip
        self._phones = ps.Decoder(allphone=str(model / "en-us-phone.lm.bin"), lw=2.0, **common)

    def _open_decoder(self, ps, prons: dict[str, tuple[str, ...]], arpa: Path,  # type: ignore[no-untyped-def]
                      common: dict[str, object]):  # fmt: skip
        """Test 4's decoder: a unigram model (ARPA) of the dictionary words the bundled English model knows, with
        that model's unigram probabilities and the commands' raised by ``command_bonus_log10``."""
        cfg = self.config
        model = _model_dir()
        lm = ps.NGramModel(ps.Config(loglevel="FATAL"), ps.LogMath(), str(model / "en-us.lm.bin"))
        to_log10 = math.log10(1.0001)  # pocketsphinx's log base
        log10p = {}
        for w in prons:
            p = lm.prob([w]) * to_log10
            if p > -99.0:  # words the model does not know come back as log(0)
                log10p[w] = p + (cfg.command_bonus_log10 if w in cfg.vocabulary else 0.0)
        missing = [w for w in cfg.vocabulary if w not in log10p]
        if missing:
            raise UserError(f"vocabulary words {missing} are not in pocketsphinx's English language model")
        self.open_words = len(log10p)
        top = max(log10p.values())
        norm = top + math.log10(sum(10 ** (p - top) for p in log10p.values()))
        with open(arpa, "w", encoding="utf-8") as f:
            f.write(f"\\data\\\nngram 1={len(log10p) + 2}\n\n\\1-grams:\n-99 <s>\n0 </s>\n")
            f.writelines(f"{p - norm:.5f} {w}\n" for w, p in log10p.items())
            f.write("\n\\end\\\n")
        return ps.Decoder(lm=str(arpa), dict=str(model / "cmudict-en-us.dict"), wip=cfg.open_wip, **common)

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

    @staticmethod
    def _audio(pcm_16k: np.ndarray) -> np.ndarray:
        pcm = np.asarray(pcm_16k)
        if pcm.ndim != 1 or pcm.dtype != np.int16:
            raise UserError(f"audio must be 1-D int16 samples at {SAMPLE_RATE_HZ} Hz, got {pcm.dtype} {pcm.shape}")
        return pcm

    def score(self, pcm_16k: np.ndarray) -> tuple[str | None, float, int]:
        """``(commands grammar's word or None, confidence, word frames)`` without the accept/refuse decision."""
        pcm = self._audio(pcm_16k)
        word, a_gram, frames = self._decode(self._grammar, pcm)
        if word is None or frames == 0:
            return None, -math.inf, 0
        _, a_phone, _ = self._decode(self._phones, pcm)
        return word, (a_gram - a_phone) / frames, frames

    def same_word(self, heard: str | None, word: str) -> bool:
        """Whether the open-vocabulary answer ``heard`` is the command ``word``: that one word, or one word the
        dictionary pronounces exactly like it."""
        return heard is not None and heard.strip() in (word, *[h for h, c in self.homophones.items() if c == word])

    def analyse(self, pcm_16k: np.ndarray) -> Hearing:
        """Every decoder's answer on ``pcm_16k`` (1-D int16 at 16 kHz) and which tests refuse it."""
        pcm = self._audio(pcm_16k)
        cfg = self.config
        rms = float(np.sqrt(np.mean(pcm.astype(np.float64) ** 2))) if pcm.size else 0.0
        if rms < cfg.min_rms:
            quiet = f"utterance too quiet (RMS {rms:.0f} < {cfg.min_rms:.0f}): nothing heard"
            return Hearing(rms, None, -math.inf, 0, None, None, ("quiet",), quiet)
        word, conf, frames = self.score(pcm)
        if word is None:
            return Hearing(rms, None, -math.inf, 0, None, None, ("grammar",), "no vocabulary word heard")
        garbage = self._decode(self._garbage, pcm)[0] if self._garbage is not None else word
        heard = self._decode(self._open, pcm)[0] if self._open is not None else word
        why: dict[str, str] = {}
        if garbage not in cfg.vocabulary:
            why["garbage"] = f"heard {garbage!r}, which is not a command word"
        if conf < cfg.min_confidence:
            why["ratio"] = f"not sure it was {word!r} (confidence {conf:.2f} < {cfg.min_confidence}): say again"
        if not self.same_word(heard, word):
            why["open"] = f"the open-vocabulary decoder heard {heard or 'nothing'!r}, not {word!r}: say again"
        refused = tuple(layer for layer in LAYERS if layer in why)
        return Hearing(rms, word, conf, frames, garbage, heard, refused, why[refused[0]] if refused else "")

    def recognize(self, pcm_16k: np.ndarray) -> Recognition:
        """The vocabulary word in ``pcm_16k`` (1-D int16 at 16 kHz).

        Raises:
            Refusal: too quiet, no word found, a filler word, a confidence below
                :attr:`SpeechConfig.min_confidence`, or another word by the open-vocabulary decoder.
        """
        h = self.analyse(pcm_16k)
        if not h.accepted or h.word is None:
            raise Refusal(h.reason)
        return Recognition(h.word, h.confidence, h.frames)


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
