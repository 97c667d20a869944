"""Templates: the shipped files, the YAML round trip and the rigid alignment that makes the comparison independent
of where the garment lies."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cml.data.tables import NUM_LANDMARKS
from cml.robot.manipulation.templates import (
    align_template,
    fit_rigid,
    fit_template,
    load_templates,
    read_template,
    template_errors,
    write_template,
)

EXPECTED = {"Tee", "Sweater", "Tank", "Shorts", "Jeans", "Skirt", "none"}


def rigid(points: np.ndarray, angle: float, shift: tuple[float, float]) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return points @ np.array([[c, -s], [s, c]]).T + np.asarray(shift)


def test_every_garment_category_ships_a_template() -> None:
    templates = load_templates()
    assert set(templates) == EXPECTED
    tee = templates["Tee"]
    assert tee.relevant.tolist() == [True, True, True, True, False, False, True, True]
    assert np.allclose(np.nanmean(tee.points_m, axis=0), 0.0, atol=1e-4)  # centred
    assert tee.points_m[0, 1] > 0 > tee.points_m[6, 1]  # collar up, hem down
    assert templates["Jeans"].relevant.tolist() == [False, False, False, False, True, True, True, True]


def test_yaml_round_trip(tmp_path: Path) -> None:
    t = load_templates()["Shorts"]
    back = read_template(write_template(t, tmp_path / "shorts.yaml"))
    assert back.category == t.category and np.array_equal(back.relevant, t.relevant)
    assert np.allclose(back.points_m[t.relevant], t.points_m[t.relevant], atol=1e-5)


def test_fit_rigid_recovers_a_rotation_and_shift() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(6, 2))
    r, t = fit_rigid(src, rigid(src, 0.7, (0.3, -0.2)))
    assert np.allclose(r, [[np.cos(0.7), -np.sin(0.7)], [np.sin(0.7), np.cos(0.7)]], atol=1e-9)
    assert np.allclose(t, [0.3, -0.2], atol=1e-9)


@pytest.mark.parametrize("robust", [False, True])
def test_alignment_is_invariant_to_a_rigid_move_of_the_garment(robust: bool) -> None:
    t = load_templates()["Tee"]
    rng = np.random.default_rng(1)
    garment = np.where(t.relevant[:, None], t.points_m + rng.normal(scale=0.03, size=(NUM_LANDMARKS, 2)), np.nan)
    use = t.relevant.copy()
    use[6] = False  # one hem landmark unseen
    base_aligned = align_template(t, garment, use, robust)
    base_err = template_errors(t, garment)
    for angle, shift in [(0.4, (0.1, 0.05)), (-2.5, (-0.2, 0.3)), (np.pi, (0.0, 0.0))]:
        moved = rigid(np.nan_to_num(garment), angle, shift)
        moved[~t.relevant] = np.nan
        aligned = align_template(t, moved, use, robust)
        # the targets move with the garment, the distances do not change
        assert np.allclose(aligned[t.relevant], rigid(base_aligned[t.relevant], angle, shift), atol=1e-9)
        assert np.allclose(template_errors(t, moved)[t.relevant], base_err[t.relevant], atol=1e-9)


def test_robust_alignment_ignores_one_misplaced_landmark() -> None:
    t = load_templates()["Tee"]
    garment = t.points_m.copy()
    garment[2] += [0.0, -0.25]  # the left sleeve dragged far off
    plain = template_errors(t, garment)
    aligned = align_template(t, garment, t.relevant, robust=True)
    robust = np.linalg.norm(garment - aligned, axis=1)
    assert np.nanmax(np.delete(robust, 2)) < 1e-9  # the others are exactly in place
    assert robust[2] == pytest.approx(0.25, abs=1e-9)
    assert np.nanmax(np.delete(plain, 2)) > 0.02  # plain least squares spreads the error over all of them


def test_an_alignment_tie_goes_to_the_preferred_set() -> None:
    # A skirt folded at the waist: its waist pair fits the template, and so does its hem pair on its own (the flap
    # moved rigidly). Both fits have two agreeing landmarks; ``prefer`` decides, and the fitted set is returned.
    t = load_templates()["Skirt"]
    garment = t.points_m.copy()
    hems = np.zeros(NUM_LANDMARKS, bool)
    hems[[6, 7]] = True
    waist = np.zeros(NUM_LANDMARKS, bool)
    waist[[4, 5]] = True
    garment[hems] = rigid(t.points_m[hems], 0.1, (0.0, 0.3))
    for want in (hems, waist):
        aligned, fitted = fit_template(t, garment, t.relevant, robust=True, prefer=want)
        assert np.array_equal(fitted, want)
        assert np.abs(aligned[want] - garment[want]).max() < 1e-9  # the preferred pair is exactly in place
        assert np.abs(aligned[~want & t.relevant] - garment[~want & t.relevant]).max() > 0.2
    plain, fitted = fit_template(t, garment, t.relevant, robust=True)
    assert fitted.sum() == 2
    assert np.array_equal(plain, align_template(t, garment, t.relevant, robust=True), equal_nan=True)
    more = garment.copy()
    more[7] += [0.2, 0.0]  # now only the waist pair agrees: a preference for the hems cannot outvote it
    _, fitted = fit_template(t, more, t.relevant, robust=True, prefer=hems)
    assert np.array_equal(fitted, waist)
