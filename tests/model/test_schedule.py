"""The speed schedule's table and rule (halfcar_tune.model.schedule)."""

from __future__ import annotations

import pytest

from halfcar_tune.errors import ParameterError
from halfcar_tune.model.schedule import SCHEDULE_STEP, schedule_speeds, scheduled_speed


@pytest.mark.parametrize(("speed", "table"), [
    (20.0, 20.0), (20.4, 20.0), (20.5, 21.0), (23.7, 24.0), (16.2, 16.0), (15.0, 15.0),
    (25.0, 25.0), (13.49, 13.0), (0.4, 1.0)])
def test_a_car_runs_the_controller_of_the_nearest_table_speed(speed: float, table: float
                                                              ) -> None:
    assert SCHEDULE_STEP == 1.0
    assert scheduled_speed(20.0, speed) == pytest.approx(table, abs=1e-12)


def test_the_table_is_anchored_at_the_nominal_speed() -> None:
    assert scheduled_speed(20.5, 20.2) == pytest.approx(20.5)
    assert schedule_speeds(20.0, 15.0, 25.0) == tuple(float(v) for v in range(15, 26))
    assert schedule_speeds(20.5, 15.0, 25.0) == tuple(v + 0.5 for v in range(15, 26))  # ties up


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_a_speed_that_is_not_positive_and_finite_is_refused(bad: float) -> None:
    with pytest.raises(ParameterError, match="speed must be positive"):
        scheduled_speed(20.0, bad)


def test_a_nominal_speed_with_many_digits_is_its_own_table_speed() -> None:
    """60 km/h: the nominal speed comes back exactly, once in the table, and a tie (to
    rounding) goes to the faster."""
    v0 = 50.0 / 3.0
    assert scheduled_speed(v0, v0) == v0
    table = schedule_speeds(v0, 15.0, 25.0)
    assert table.count(v0) == 1 and len(set(table)) == len(table)
    assert scheduled_speed(15.4, 16.9) == pytest.approx(17.4)
    assert scheduled_speed(20.1, 15.6) == pytest.approx(16.1)
