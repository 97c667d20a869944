"""The transition model, the database matching, the estimator's refusals of frames it cannot judge."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cml.classic.trousers.config import FEATURES, MatchConfig
from cml.classic.trousers.estimator import (
    FeatureDatabase,
    Matcher,
    StateEstimator,
    similarities,
    successors,
)
from cml.classic.trousers.features import FlowFeatures
from cml.classic.trousers.flow import SkinModel
from cml.robot.sim.dressing_states import FAILURE_PHASE, FAILURE_STATES, STATES, UNKNOWN


def test_success_phases_advance_in_order() -> None:
    assert successors(1) == (1, 2, 5, 6, 7, 8, 9, 10)
    assert 1 not in successors(2) and 4 not in successors(2)
    assert successors(3) == (3, 4)
    assert successors(4) == (4,)


def test_failures_are_entered_from_their_phase_and_lead_back_to_it() -> None:
    for f in FAILURE_STATES:
        assert f in successors(FAILURE_PHASE[f])
        assert FAILURE_PHASE[f] in successors(f)
        assert f in successors(f)
    for late in (3, 4):
        assert not set(successors(late)) & set(FAILURE_STATES) - {11}
    assert set(successors(UNKNOWN)) == set(STATES)
    with pytest.raises(ValueError, match="unknown dressing state"):
        successors(12)


def _features(k: int) -> FlowFeatures:
    """A feature set that is a one-hot 'signature' of ``k`` (distinct k never overlap)."""
    fm, fr, fl = np.zeros(12), np.zeros(144), np.zeros(8)
    fm[k % 12], fr[k], fl[k % 8] = 1.0, 1.0, 0.5
    return FlowFeatures(fm, fr, fl, 100)


def _db() -> FeatureDatabase:
    db = FeatureDatabase()
    for state in STATES:
        for _ in range(3):
            db.add(_features(state), state)
    return db


def test_similarity_is_one_for_an_identical_entry_and_respects_the_weights() -> None:
    db = _db()
    sim = similarities(db, _features(3), {k: 1.0 for k in FEATURES})
    assert sim[db.states == 3].min() == pytest.approx(1.0)
    assert sim[db.states == 4].max() < 1.0
    only_fr = similarities(db, _features(3), {"Fm": 0.0, "Fr": 1.0, "Fl": 0.0})
    assert only_fr[db.states == 4].max() == 0.0  # the Fr one-hots of 3 and 4 do not overlap
    with pytest.raises(ValueError, match="positive"):
        similarities(db, _features(3), {k: 0.0 for k in FEATURES})


def test_transition_model_keeps_the_estimate_from_jumping_phases() -> None:
    db = _db()
    with_model = Matcher(db, MatchConfig(confirm_frames=1), start=1)
    assert with_model.step(_features(4)).state in successors(1)  # phase 4 is not reachable from phase 1
    free = Matcher(db, MatchConfig(confirm_frames=1, transitions=False), start=1)
    assert free.step(_features(4)).state == 4


def test_a_new_state_must_win_confirm_frames_in_a_row() -> None:
    m = Matcher(_db(), MatchConfig(confirm_frames=2), start=1)
    assert m.step(_features(2)).state == 1
    assert m.step(_features(1)).state == 1  # the streak is broken
    assert m.step(_features(2)).state == 1
    e = m.step(_features(2))
    assert e.state == 2 and e.success and e.phase == 2 and e.failure is None
    f = m.step(_features(11))
    f = m.step(_features(11))
    assert f.state == 11 and f.success is False and f.phase == 2 and f.failure == 11


def test_unjudged_frame_is_unknown_and_keeps_the_carried_state() -> None:
    m = Matcher(_db(), MatchConfig(confirm_frames=1), start=2)
    e = m.step(None, "no flow in the clothing region")
    assert e.state == UNKNOWN and e.name == "unknown" and not e.judged and "no flow" in e.reason
    assert e.carried == 2


def test_database_round_trip(tmp_path: Path) -> None:
    db = _db()
    db.save(tmp_path / "db.npz")
    back = FeatureDatabase.load(tmp_path / "db.npz")
    np.testing.assert_array_equal(back.states, db.states)
    for k in FEATURES:
        np.testing.assert_array_equal(back.arrays()[k], db.arrays()[k])
    with pytest.raises(ValueError, match="empty"):
        FeatureDatabase().arrays()
    with pytest.raises(ValueError, match="unknown"):
        db.add(_features(1), UNKNOWN)


def _estimator() -> StateEstimator:
    rgb = np.full((120, 160, 3), (220, 180, 160), np.uint8)
    legs = np.zeros((120, 160), bool)
    legs[20:110, 60:70] = True
    return StateEstimator(_db(), legs, SkinModel(rgb, legs))


def test_still_frames_give_unknown_with_a_reason() -> None:
    est = _estimator()
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    first = est.update(frame)
    assert first.state == UNKNOWN and "first frame" in first.reason
    e = est.update(frame.copy())  # nothing moved: no clothing region to judge
    assert e.state == UNKNOWN and e.reason
    assert e.carried == 1


def test_estimator_refuses_frames_of_the_wrong_shape() -> None:
    est = _estimator()
    with pytest.raises(ValueError, match="frames must be"):
        est.update(np.zeros((120, 160), np.uint8))
    with pytest.raises(ValueError, match="frames must be"):
        est.update(np.zeros((60, 80, 3), np.uint8))


def test_skin_model_needs_leg_pixels() -> None:
    from cml.classic.trousers.flow import UnknownState

    with pytest.raises(UnknownState, match="no legs"):
        SkinModel(np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10), bool))
