"""The ladder of an LQG run as text: each ``<=`` checked, the costs of each step."""

from __future__ import annotations

import dataclasses

import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.output.ladder import sensor_ladder_lines
from halfcar_tune.study.yardsticks.sensor_bounds import sensor_bounds


@pytest.fixture(scope="module")
def sb():
    b = sensor_bounds(prepare("paper-sensors"))
    assert b is not None
    return b


def test_ordered_ladder_and_costs(sb) -> None:
    best = sb.sensors.comfort * 1.25
    lines = sensor_ladder_lines(best, 0.9 * sb.state.comfort, sb, same_weights_state=0.5 * best)
    assert "out of order" not in lines[0]
    assert lines[0].count("<=") == 3
    assert f"output-feedback bound {sb.sensors.comfort:.5g}" in lines[0]
    assert sb.caps  # paper-sensors has paper's buildability caps
    assert "with the travel, tyre and saturation caps" in lines[0]
    assert "what each step costs: the buildability caps, sampling and delay 11.11 %" in lines[1]
    assert ("the structural buildability limits (damping, step force), the weights' LQG "
            "structure and the search 25.0 %") in lines[1]
    plain = sensor_ladder_lines(best, None, dataclasses.replace(sb, caps={}))
    assert "what each step costs: the sensors' noise" in plain[1]
    assert plain[1].endswith("the weights' LQG structure and the search 25.0 %")
    assert "its sensors and sampling cost 100.0 %" in lines[2]


def test_a_design_below_the_bound_is_flagged(sb) -> None:
    """A best design below the output-feedback bound would mean a wrong number somewhere:
    the ladder says so instead of printing <=."""
    lines = sensor_ladder_lines(0.9 * sb.sensors.comfort, None, sb)
    assert "> (out of order!) best LQG design" in lines[0]
    assert lines[0].startswith("the ladder: sampled state feedback")


def test_no_bound_for_wk_comfort() -> None:
    assert sensor_ladder_lines(0.05, None, None) == [
        "best feasible LQG comfort 0.05 (no output-feedback bound for the Wk-weighted comfort "
        "measure)"]
    assert sensor_ladder_lines(float("nan"), None, None) == []


def test_to_dict_keys(sb) -> None:
    d = sb.to_dict()
    assert d["output_feedback"]["comfort"] == sb.sensors.comfort
    assert d["sampled_state"]["information"] == "state"
    assert len(d["sensors"]) == 7
    assert dataclasses.asdict(sb.sensors)["delay_samples"] == 1


def test_each_sensor_cost_says_what_it_compares(sb) -> None:
    """Issue 26 item 20: the two sensor costs on adjacent lines (30.4 % and 2.3 % on a run of
    paper-sensors) say what each compares. Failed on 0fb6274: no word on either."""
    best = sb.sensors.comfort * 1.25
    lines = sensor_ladder_lines(best, 0.9 * sb.state.comfort, sb, same_weights_state=0.5 * best)
    miss = 100 * (sb.sensors.comfort / sb.state.comfort - 1)
    assert (f"the sensors' noise and what they miss {miss:.1f} % (the output-feedback bound "
            "over the sampled state-feedback bound: the best controller of each kind)"
            ) in lines[1]
    assert ("(this design's LQG comfort over the same weights' continuous state feedback: one "
            "weight set, not the best of each kind as in the step costs above)") in lines[2]
