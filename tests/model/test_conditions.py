"""Operating conditions in a scenario file: parsing, the nominal first, one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from halfcar_tune.cli import main
from halfcar_tune.errors import ParameterError, ScenarioError
from halfcar_tune.model.conditions import Condition, ConditionSet
from halfcar_tune.model.road import RoadParams
from halfcar_tune.model.scenario import load_scenario
from halfcar_tune.model.vehicle import VehicleParams

BASE = "[road]\nspeed = 20.0\ngd_n0 = 1e-5\n"


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_conditions_are_parsed_with_the_nominal_first(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, BASE + """
[[conditions]]
name = "fast"
road.speed = 30.0

[[conditions]]
name = "heavy-rough"
vehicle = { m_p1 = 175.0, m_p2 = 175 }
gd_n0_scale = 2.0
"""))
    assert s.conditions is not None
    assert s.conditions.names == ("nominal", "fast", "heavy-rough")
    assert s.conditions.nominal.is_nominal_copy
    v, r = s.conditions.conditions[2].apply(s.vehicle, s.road)
    assert (v.m_p1, v.m_p2, v.m) == (175.0, 175.0, s.vehicle.m)
    assert r.gd_n0 == pytest.approx(2e-5, rel=1e-15) and r.speed == 20.0
    v, r = s.conditions.conditions[1].apply(s.vehicle, s.road)
    assert v == s.vehicle and r.speed == 30.0 and r.gd_n0 == 1e-5


def test_a_scenario_without_conditions_has_none() -> None:
    assert load_scenario("paper").conditions is None


def test_the_bundled_robust_scenario() -> None:
    """12 conditions: 3 speeds x 2 seat loads x 2 roughnesses, the nominal (20 m/s, 75 kg,
    the calibrated road) first, calibrated like ``paper``."""
    s = load_scenario("paper-robust")
    paper = load_scenario("paper")
    assert s.conditions is not None and len(s.conditions) == 12
    assert s.conditions.names[0] == "v20-base-1x"
    assert (s.vehicle, s.road, s.limits, s.weights, s.calibration) == (
        paper.vehicle, paper.road, paper.limits, paper.weights, paper.calibration)
    seen = set()
    for c in s.conditions:
        v, r = c.apply(s.vehicle, s.road)
        seen.add((r.speed, v.m_p1, v.m_p2, r.gd_n0 / s.road.gd_n0))
    assert seen == {(speed, m, m, g) for speed in (10.0, 20.0, 30.0) for m in (75.0, 175.0)
                    for g in (1.0, 2.0)}


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[[conditions]]\nname = 'a'\nvehicle = { mass = 3.0 }\n",
         r"conditions 'a': unknown key vehicle\.mass \(known: "),
        ("[[conditions]]\nname = 'a'\nroad = { speed = -3.0 }\n",
         r"conditions 'a': road\.speed must be positive, got -3\.0"),
        ("[[conditions]]\nname = 'a'\nvehicle = { m_p1 = 'heavy' }\n",
         r"conditions 'a': vehicle\.m_p1 must be a number, got str 'heavy'"),
        ("[[conditions]]\nname = 'a'\n[[conditions]]\nname = 'a'\n",
         r"conditions: duplicate name 'a'"),
        ("[[conditions]]\nname = 'nominal'\n", r"conditions: duplicate name 'nominal'"),
        ("[[conditions]]\nname = 'a b'\n", r"conditions: name 'a b' must be 1 to 40"),
        ("[[conditions]]\nroad = { speed = 3.0 }\n", r"conditions\[0\]: name must be a string"),
        ("[[conditions]]\nname = 'a'\nlimits = { x = 1.0 }\n",
         r"conditions 'a': unknown key limits \(known: name, description, vehicle, road, "),
        ("[[conditions]]\nname = 'a'\ngd_n0_scale = 0\n",
         r"conditions 'a': gd_n0_scale must be a positive finite number, got 0"),
        ("[[conditions]]\nname = 'a'\nroad = 3\n", r"conditions 'a': road must be a table"),
        ("conditions = 3\n", r"conditions must be an array of tables"),
        ("nominal_name = 'base'\n", r"nominal_name is given but there are no"),
    ],
)
def test_bad_conditions_are_one_line_errors_naming_condition_and_field(
        tmp_path: Path, text: str, match: str) -> None:
    p = write(tmp_path, BASE + text if text.startswith("[[") else text + BASE)
    with pytest.raises(ScenarioError, match=match) as info:
        load_scenario(p)
    assert str(p) in str(info.value) and "\n" not in str(info.value)


def test_cli_exit_2_on_a_bad_condition(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    p = write(tmp_path, BASE + "[[conditions]]\nname = 'slow'\nroad = { speed = 0.0 }\n")
    assert main(["evaluate", "--scenario", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "conditions 'slow': road.speed must be positive" in err


def test_condition_set_rules() -> None:
    with pytest.raises(ParameterError, match="must be the nominal one"):
        ConditionSet((Condition("a", road=(("speed", 3.0),)),))
    with pytest.raises(ParameterError, match="at least the nominal"):
        ConditionSet(())
    c = Condition("x", vehicle=(("m_p1", 100.0),), road=(("gd_n0", 3e-5),), gd_n0_scale=2.0)
    v, r = c.apply(VehicleParams(), RoadParams())
    assert v.m_p1 == 100.0 and r.gd_n0 == pytest.approx(6e-5, rel=1e-15)
