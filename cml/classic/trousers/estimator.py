"""Clothing-state estimation: the feature database, its similarity, the state transition model and the estimator.

- :class:`FeatureDatabase`: labelled feature sets from image streams of successful dressing (states 1-4) and of
  each failure type (5-11), saved as one ``.npz``.
- :func:`similarities`: the weighted sum of the three features' histogram intersections between a frame's features
  and every database entry.
- :data:`SUCCESSORS`: the transition model. Success phases advance in order (1 -> 2 -> 3 -> 4); each failure is
  entered from the phase where it occurs (5-10 from phase 1, and from phase 2 too, where a leg that seemed in its
  tube comes out of it at the knee; 11 from phase 2); from a failure the estimate may go
  back to that phase (after a recovery, or when a snag frees itself), on to the next phase, or to another failure of
  the same phase (a snagged foot that ends outside its tube).
- :class:`Matcher`: per frame, scores every candidate state (all states, or only the current state's successors)
  by the mean of its ``top_k`` best database similarities and switches when a new state has won
  ``confirm_frames`` frames in a row.
- :class:`StateEstimator`: flow, clothing segmentation, features and matching for consecutive frames, timing
  every stage; a frame it cannot judge (empty mask, no flow) gives the state ``unknown`` with the reason.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cml.classic.trousers.config import FEATURES, MatchConfig, TrousersConfig
from cml.classic.trousers.features import FlowFeatures, extract_features
from cml.classic.trousers.flow import FlowComputer, SkinModel, UnknownState, segment_clothing, to_grey
from cml.robot.sim.dressing_states import FAILURE_PHASE, FAILURE_STATES, STATES, UNKNOWN, state_name

_PHASE1_FAILURES = tuple(s for s in FAILURE_STATES if FAILURE_PHASE[s] == 1)
#: The transition model: state -> the states the next estimate may take (itself included).
SUCCESSORS: dict[int, tuple[int, ...]] = {
    1: (1, 2, *_PHASE1_FAILURES),
    2: (2, 3, 11, *_PHASE1_FAILURES),
    3: (3, 4),
    4: (4,),
    **{f: (f, 1, 2, *(g for g in _PHASE1_FAILURES if g != f)) for f in _PHASE1_FAILURES},
    11: (11, 2, 3),
}


def successors(state: int) -> tuple[int, ...]:
    """The states allowed after ``state`` (all states after ``unknown``)."""
    if state == UNKNOWN:
        return tuple(STATES)
    if state not in SUCCESSORS:
        raise ValueError(f"unknown dressing state {state!r}; known: {sorted(STATES)}")
    return SUCCESSORS[state]


class FeatureDatabase:
    """Feature sets with their states, one row per labelled frame pair."""

    def __init__(self) -> None:
        self._rows: dict[str, list[np.ndarray]] = defaultdict(list)
        self._states: list[int] = []
        self._arrays: dict[str, np.ndarray] | None = None

    def add(self, features: FlowFeatures, state: int) -> None:
        """Add one labelled feature set (``state`` in 1-11)."""
        state_name(state)
        if state == UNKNOWN:
            raise ValueError("the database holds labelled states 1-11, not unknown")
        self._rows["Fm"].append(features.fm)
        self._rows["Fr"].append(features.fr)
        self._rows["Fl"].append(features.fl)
        self._states.append(int(state))
        self._arrays = None

    def __len__(self) -> int:
        return len(self._states)

    @property
    def states(self) -> np.ndarray:
        return np.asarray(self._states, np.int64)

    def arrays(self) -> dict[str, np.ndarray]:
        """``{"Fm": (n, B), "Fr": (n, B), "Fl": (n, B)}`` float64."""
        if self._arrays is None:
            if not self._states:
                raise ValueError("the feature database is empty")
            self._arrays = {k: np.stack(v) for k, v in self._rows.items()}
        return self._arrays

    def counts(self) -> dict[int, int]:
        """Entries per state."""
        values, counts = np.unique(self.states, return_counts=True)
        return {int(v): int(c) for v, c in zip(values, counts, strict=True)}

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, states=self.states, **self.arrays())  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: str | Path) -> FeatureDatabase:
        db = cls()
        with np.load(path) as z:
            for k in FEATURES:
                db._rows[k] = list(z[k])
            db._states = [int(s) for s in z["states"]]
        return db


def similarities(db: FeatureDatabase, features: FlowFeatures, weights: dict[str, float]) -> np.ndarray:
    """``(len(db),)`` weighted histogram-intersection similarity in ``[0, 1]`` of ``features`` to every entry
    (weights renormalised over the features with a positive weight)."""
    arr = db.arrays()
    query = {"Fm": features.fm, "Fr": features.fr, "Fl": features.fl}
    total = sum(w for w in weights.values() if w > 0)
    if total <= 0:
        raise ValueError(f"at least one feature weight must be positive, got {weights}")
    out = np.zeros(len(db))
    for k, w in weights.items():
        if w <= 0:
            continue
        inter = np.minimum(arr[k], query[k]).sum(1)
        if k == "Fl":  # area ratios, not a distribution: intersection over the larger total
            inter = inter / np.maximum(np.maximum(arr[k].sum(1), query[k].sum()), 1e-9)
        out += (w / total) * inter
    return out


@dataclass
class StateEstimate:
    """The estimate for one frame.

    Attributes:
        state: 1-11, or 0 (unknown) when this frame could not be judged (then ``reason`` says why).
        name: the state's name.
        success: whether the state is a success phase (None when unknown).
        phase: the current phase (1-4); for a failure, the phase it occurred in.
        failure: the failure state (5-11), None when succeeding or unknown.
        judged: False when this frame could not be judged.
        reason: why the frame could not be judged.
        scores: the candidates' scores.
        carried: the state the estimator holds after this frame (the last judged state when this one is unknown):
            what a controller acts on.
    """

    state: int
    name: str
    success: bool | None
    phase: int | None
    failure: int | None
    judged: bool = True
    reason: str = ""
    scores: dict[int, float] = field(default_factory=dict)
    carried: int = UNKNOWN


def make_estimate(state: int, reason: str = "", scores: dict[int, float] | None = None,
                  carried: int | None = None) -> StateEstimate:
    """The estimate of ``state`` (0: unknown, with ``reason``); ``carried`` defaults to ``state``."""
    held = state if carried is None else carried
    if state == UNKNOWN:
        return StateEstimate(UNKNOWN, "unknown", None, None, None, False, reason or "not judged", {}, held)
    fail = state in FAILURE_STATES
    return StateEstimate(state, state_name(state), not fail, FAILURE_PHASE[state] if fail else state,
                         state if fail else None, True, reason, scores or {}, held)


class Matcher:
    """Database matching with the transition model and confirmation (see the module docstring)."""

    def __init__(self, db: FeatureDatabase, config: MatchConfig | None = None, start: int = 1) -> None:
        self.db = db
        self.config = config or MatchConfig()
        self._db_states = db.states
        self.reset(start)

    def reset(self, state: int = 1) -> None:
        self.state = state
        self._pending, self._pending_count = UNKNOWN, 0

    def step(self, features: FlowFeatures | None, reason: str = "") -> StateEstimate:
        """The estimate after one more frame pair (``features`` None: the frame could not be judged)."""
        if features is None:
            return make_estimate(UNKNOWN, reason or "no features", carried=self.state)
        sim = similarities(self.db, features, self.config.weights)
        allowed = successors(self.state) if self.config.transitions else tuple(STATES)
        scores: dict[int, float] = {}
        for s in allowed:
            v = sim[self._db_states == s]
            if len(v):
                k = min(self.config.top_k, len(v))
                scores[s] = float(np.mean(np.partition(v, len(v) - k)[-k:]))
        if not scores:
            return make_estimate(UNKNOWN, "no database entries for the allowed states", carried=self.state)
        best = max(scores, key=lambda s: scores[s])
        if best == self.state:
            self._pending, self._pending_count = UNKNOWN, 0
        else:
            self._pending_count = self._pending_count + 1 if best == self._pending else 1
            self._pending = best
            if self._pending_count >= self.config.confirm_frames or self.state == UNKNOWN:
                self.state, self._pending, self._pending_count = best, UNKNOWN, 0
        return make_estimate(self.state, scores=scores)


class StateEstimator:
    """The whole state estimation for consecutive frames of one camera.

    Args:
        db: the labelled feature database.
        leg_mask: ``(H, W) bool`` the projected 3-D leg model at the frames' size.
        skin: the skin colour (see :class:`SkinModel`).
        config: the baseline's settings (flow, features, matching).
        start: the state the dressing starts in.

    Attributes:
        timings_s: per stage (``flow``, ``segment``, ``features``, ``match``) the seconds of every call.
    """

    def __init__(self, db: FeatureDatabase, leg_mask: np.ndarray, skin: SkinModel,
                 config: TrousersConfig | None = None, start: int = 1) -> None:
        self.config = cfg = config or TrousersConfig()
        self.flow = FlowComputer(cfg.flow.method)
        self.leg_mask = leg_mask
        self.skin = skin
        self.matcher = Matcher(db, cfg.match, start)
        self._prev: np.ndarray | None = None
        self.timings_s: dict[str, list[float]] = defaultdict(list)
        self.last_flow: np.ndarray | None = None
        self.last_mask: np.ndarray | None = None

    def reset(self, state: int = 1) -> None:
        self.matcher.reset(state)
        self._prev = None

    def features(self, prev_rgb: np.ndarray, rgb: np.ndarray) -> FlowFeatures:
        """Flow, clothing region and features of one frame pair (timed).

        Raises:
            UnknownState: for an empty clothing region or no flow.
        """
        t0 = time.perf_counter()
        flow = self.flow(to_grey(prev_rgb), to_grey(rgb))
        t1 = time.perf_counter()
        mask = segment_clothing(rgb, flow, self.leg_mask, self.skin, self.config.flow)
        t2 = time.perf_counter()
        self.last_flow, self.last_mask = flow, mask
        self.timings_s["flow"].append(t1 - t0)
        self.timings_s["segment"].append(t2 - t1)
        try:
            return extract_features(flow, mask, self.config.flow, self.config.features)
        finally:
            self.timings_s["features"].append(time.perf_counter() - t2)

    def update(self, rgb: np.ndarray) -> StateEstimate:
        """Feed the next frame ``(H, W, 3) uint8``; the estimate after it (the first frame only primes the flow).

        Raises:
            ValueError: for a frame that is not ``(H, W, 3) uint8`` of the leg mask's size.
        """
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8 or rgb.shape[:2] != self.leg_mask.shape:
            raise ValueError(f"frames must be (H, W, 3) uint8 of the leg mask's size {self.leg_mask.shape}, got "
                             f"{rgb.shape} {rgb.dtype}")
        prev, self._prev = self._prev, rgb
        if prev is None:
            return make_estimate(UNKNOWN, "first frame (no flow yet)", carried=self.matcher.state)
        try:
            feats: FlowFeatures | None = self.features(prev, rgb)
            reason = ""
        except UnknownState as e:
            feats, reason = None, str(e)
        t0 = time.perf_counter()
        est = self.matcher.step(feats, reason)
        self.timings_s["match"].append(time.perf_counter() - t0)
        return est
