"""The speed law by distance to the user: its values, its continuity choice and its monotonicity."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.arm_dressing.speed import SpeedLaw
from cml.errors import UserError


def test_paper_values() -> None:
    law = SpeedLaw(d_stop_m=0.05, v_max_mps=0.2)
    assert law.reduction(0.02) == 1.0 and law.speed(0.02) == 0.0  # closer than d_stop: stop
    assert law.reduction(0.05) == pytest.approx(1.0)  # at d_stop: (d - d_stop)^gamma = 0
    # 1 - 0.9 * 1^0.4 = 0.1 at one metre beyond d_stop; 1 - 0.9 * 0.1^0.4 at 0.1 m.
    assert law.reduction(1.05) == pytest.approx(0.1)
    assert law.reduction(0.15) == pytest.approx(1 - 0.9 * 0.1**0.4)
    assert law.speed(1.05) == pytest.approx(0.9 * 0.2)
    assert law.reduction(5.0) == 0.0 and law.speed(5.0) == pytest.approx(0.2)


def test_default_d_slow_makes_the_law_continuous() -> None:
    law = SpeedLaw(d_stop_m=0.05)
    assert law.slow_m == pytest.approx(0.05 + 0.9 ** (-1 / 0.4))
    below, above = law.reduction(law.slow_m - 1e-9), law.reduction(law.slow_m + 1e-9)
    assert abs(float(below) - float(above)) < 1e-6


def test_printed_d_slow_jumps_to_full_speed() -> None:
    law = SpeedLaw(d_stop_m=0.05, d_slow_m=0.5)
    assert law.reduction(0.5) == pytest.approx(1 - 0.9 * 0.45**0.4)
    assert law.reduction(0.5001) == 0.0


@pytest.mark.parametrize("d_slow", [None, 0.4, 2.0])
def test_speed_never_falls_as_the_user_gets_farther(d_slow: float | None) -> None:
    law = SpeedLaw(d_stop_m=0.05, d_slow_m=d_slow)
    d = np.linspace(0.0, 3.0, 3001)
    v = law.speed(d)
    assert np.all(np.diff(v) >= -1e-12)
    assert np.all((v >= 0) & (v <= law.v_max_mps))


def test_unknown_distance_stops() -> None:
    assert SpeedLaw().speed(float("nan")) == 0.0


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(UserError, match="d_slow_m"):
        SpeedLaw(d_stop_m=0.3, d_slow_m=0.2)
    with pytest.raises(UserError, match="beta and gamma"):
        SpeedLaw(gamma=0.0)
