"""The recommended robustness limits (issue 28 item 2): on by default in ``paper-sensors``,
two of them in ``paper`` (the rest relaxed, with the measured reason in its file), and a run
says which a scenario relaxes."""

from __future__ import annotations

import dataclasses

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.margins import disk_gain_range
from halfcar_tune.model.robustness import RECOMMENDED, Robustness, relaxed_limits
from halfcar_tune.model.scenario import load_scenario
from halfcar_tune.study.engine.runner import robustness_line


def test_the_recommended_disk_margin_is_six_db_and_37_degrees() -> None:
    assert RECOMMENDED.min_disk_margin is not None
    low, high, phase = disk_gain_range(RECOMMENDED.min_disk_margin)
    # balanced disk: gains in [(2 - a) / (2 + a), (2 + a) / (2 - a)], phase 2 atan(a / 2)
    assert high == 1 / low and abs(high - 2.0) < 0.01  # +6.05 dB
    assert abs(phase - 37.04) < 0.01  # 2 atan(0.335)


def test_paper_sensors_holds_every_recommended_limit() -> None:
    r = load_scenario("paper-sensors").robustness
    assert r == RECOMMENDED
    assert relaxed_limits(r) == ()


def test_paper_relaxes_the_load_and_offset_limits_and_a_run_says_so() -> None:
    plant = prepare("paper")
    r = plant.scenario.robustness
    assert (r.min_disk_margin, r.max_time_constant, r.max_saturated_time_constant) == (
        0.67, 4.0, 10.0)
    assert relaxed_limits(r) == ("load_travel_ratio", "load_force", "offset_force")
    line = robustness_line(plant)
    assert line.startswith("robustness limits held: min_disk_margin 0.67, max_time_constant "
                           "4 s, max_saturated_time_constant 10 s; relaxed from the "
                           "recommended (load_travel_ratio 1, load_force 450 N, offset_force "
                           "100 N) by paper")


def test_a_looser_or_missing_limit_is_relaxed_a_tighter_one_is_not() -> None:
    assert relaxed_limits(Robustness()) == tuple(RECOMMENDED.as_dict())
    tighter = dataclasses.replace(RECOMMENDED, min_disk_margin=0.8, offset_force=50.0)
    assert relaxed_limits(tighter) == ()
    looser = dataclasses.replace(RECOMMENDED, min_disk_margin=0.5, max_time_constant=8.0)
    assert relaxed_limits(looser) == ("min_disk_margin", "max_time_constant")
