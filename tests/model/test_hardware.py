"""Scenario blocks [actuator] and [stops], and the road events."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.errors import ParameterError, ScenarioError
from halfcar_tune.model.events import RoadEvent, event_profile
from halfcar_tune.model.hardware import Actuator, Stops
from halfcar_tune.model.scenario import load_scenario


def test_paper_declares_actuator_and_stops() -> None:
    s = load_scenario("paper")
    assert s.actuator == Actuator(max_force=500.0)
    assert s.stops == Stops(travel1=0.08, travel2=0.08)
    assert s.stops.stiffnesses(s.vehicle.k1, s.vehicle.k2) == (10 * s.vehicle.k1,
                                                               10 * s.vehicle.k2)
    other = load_scenario("paper-table2")
    assert other.actuator.force_limits(450.0, 500.0) == (450.0, 500.0)  # [limits] default
    assert other.stops is None


@pytest.mark.parametrize(("text", "match"), [
    ("[actuator]\nmax_forse = 1\n", r"unknown key actuator\.max_forse"),
    ("[actuator]\nmax_force = -1\n", r"actuator\.max_force must be positive.*N"),
    ("[actuator]\nbandwidth = 'fast'\n", r"actuator\.bandwidth must be a number in Hz"),
    ("[stops]\ntravel1 = 0\n", r"stops\.travel1 must be positive.* m"),
    ("[stops]\nstiff = 1\n", r"unknown key stops\.stiff"),
    ("stops = 3\n", r"stops must be a table"),
])
def test_bad_blocks_name_the_culprit(tmp_path: Path, text: str, match: str) -> None:
    f = tmp_path / "s.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError, match=match):
        load_scenario(f)


def test_events_profiles_and_defaults() -> None:
    bump = RoadEvent("bump")
    assert (bump.resolved_height, bump.resolved_length) == (0.05, 0.5)
    prof = event_profile(bump, wheelbase=2.984, speed=20.0, dt=5e-4, lead=0.5, tail=1.0)
    assert prof.y1.max() == pytest.approx(0.05, rel=1e-4)
    assert prof.delay_steps * prof.dt == pytest.approx(2.984 / 20.0)
    np.testing.assert_array_equal(prof.y2[prof.delay_steps:], prof.y1[:-prof.delay_steps])
    assert RoadEvent("pothole").heights(np.array([0.25]))[0] == pytest.approx(-0.05)
    step = RoadEvent("step", height=0.02)
    assert list(step.heights(np.array([-1e-9, 0.0, 3.0]))) == [0.0, 0.02, 0.02]
    assert RoadEvent("ramp").heights(np.array([1.0, 5.0])).tolist() == [0.025, 0.05]
    with pytest.raises(ParameterError, match="unknown kind"):
        RoadEvent("kerb")
    with pytest.raises(ParameterError, match="length must be positive"):
        RoadEvent("bump", length=0.0)
