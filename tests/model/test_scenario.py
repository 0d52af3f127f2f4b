"""Scenario files: loading, presets, and clear errors for malformed input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import halfcar_tune
from halfcar_tune.errors import ScenarioError
from halfcar_tune.model.scenario import (
    LIMIT_PRESETS,
    list_scenarios,
    load_scenario,
    scenario_descriptions,
    shadowed_user_file,
)


def test_bundled_scenarios() -> None:
    assert {"paper", "paper-table2", "paper-literal"} <= set(list_scenarios())
    s = load_scenario("paper")
    assert s.calibration is not None and s.calibration.x90 == pytest.approx(7.7418e-3)
    assert s.limits.xp1_acc == 0.2
    lit = load_scenario("paper-literal")
    assert lit.limits.xp1_acc == pytest.approx(0.002 * 9.80665)
    assert LIMIT_PRESETS["paper-literal"].xp2_acc == pytest.approx(0.0196, rel=1e-3)
    assert load_scenario("paper-table2").weights.f2 == 8


def test_bundled_scenarios_are_package_data(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """Read through importlib.resources from inside the package, whatever the folder."""
    monkeypatch.chdir(tmp_path)
    package = Path(halfcar_tune.__file__).parent
    assert list_scenarios() == sorted(p.stem for p in (package / "scenarios").glob("*.toml"))
    assert Path(load_scenario("paper").source) == package / "scenarios" / "paper.toml"
    descriptions = scenario_descriptions()
    assert list(descriptions) == list_scenarios()
    assert all(d and "\n" not in d for d in descriptions.values())


def test_user_scenarios_in_the_working_directory(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """A name is a bundled scenario first, then studies/NAME.toml of the working directory;
    the user's file with a bundled name is read by its path only, and is reported hidden."""
    monkeypatch.chdir(tmp_path)
    assert shadowed_user_file("paper") is None
    (tmp_path / "studies").mkdir()
    (tmp_path / "studies" / "mine.toml").write_text("[road]\nspeed = 30.0\n")
    (tmp_path / "studies" / "paper.toml").write_text("[road]\nspeed = 35.0\n")
    mine = load_scenario("mine")
    assert mine.name == "mine" and mine.road.speed == 30.0
    assert load_scenario("paper").road.speed == 20.0
    assert load_scenario("studies/paper.toml").road.speed == 35.0
    assert shadowed_user_file("paper") == Path("studies/paper.toml")
    assert shadowed_user_file("mine") is None
    assert list_scenarios() == ["paper", "paper-literal", "paper-robust", "paper-sensors",
                              "paper-table2"]
    with pytest.raises(ScenarioError, match=r"unknown scenario 'nope' \(bundled: paper, "
                       r"paper-literal, paper-robust, paper-sensors, paper-table2; in studies/: "
                       r"mine, "
                       r"paper; "
                       r"or a path"):
        load_scenario("nope")


def test_loaded_scenario_is_cached_until_the_file_changes(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """A file read once is not read again while its resolved path, modification time and size
    stay the same, whichever way it is named."""
    monkeypatch.chdir(tmp_path)
    p = write(tmp_path, "[road]\nspeed = 30.0\n")
    a = load_scenario(p)
    assert load_scenario(p) is a
    assert load_scenario("s.toml") is not a  # another spelling: its own source string
    assert load_scenario("s.toml") is load_scenario("s.toml")
    assert load_scenario("paper") is load_scenario("paper")
    p.write_text("[road]\nspeed = 31.25\n")
    assert load_scenario(p) is not a and load_scenario(p).road.speed == 31.25


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[vehicle]\nm = -3.0\n", r"vehicle\.m must be positive"),
        ("[vehicle]\nmass = 3.0\n", r"unknown key vehicle\.mass"),
        ("[road]\nspeed = 'fast'\n", r"road\.speed must be a number"),
        ("[road]\nspeed = nan\n", r"road\.speed must be finite"),
        ("[limits]\npreset = 'loose'\n", r"unknown preset 'loose'"),
        ("[weights]\nf1 = -1\n", r"weights\.f1 must be non-negative"),
        ("[bogus]\n", r"unknown key 'bogus'"),
        ("[vehicle\nm = 1\n", r"malformed TOML"),
        ("vehicle = 3\n", r"vehicle must be a table \(got 3\)"),
    ],
)
def test_malformed_scenarios_name_the_culprit(tmp_path: Path, text: str, match: str) -> None:
    p = write(tmp_path, text)
    with pytest.raises(ScenarioError, match=match) as info:
        load_scenario(p)
    assert str(p) in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_file_and_unknown_name(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match=r"unknown scenario 'nope'.*paper"):
        load_scenario("nope")


def test_partial_scenario_takes_defaults(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, "[road]\nspeed = 30.0\n[weights]\nx = 5\n"))
    assert s.road.speed == 30.0 and s.road.gd_n0 == 256e-6
    assert s.weights.x == 5 and s.weights.f2 == 8
    assert s.vehicle.m == 1794.4


# ----------------------------------------------------------------------------- issue 17
PAPER_GD_N0 = 1.659e-5
"""The calibrated Gd(n0) of the paper scenario [m^3] (printed to 4 digits)."""


def _copied_paper(tmp_path: Path, extra: str, calibration: str = "") -> Path:
    text = (Path(halfcar_tune.__file__).parent / "scenarios" / "paper.toml").read_text()
    text = text.replace("[road]\n", f"{extra}\n[road]\n", 1)
    if calibration:
        text = text.replace("x90 = 7.7418e-3", f"x90 = 7.7418e-3\n{calibration}", 1)
    p = tmp_path / "copy.toml"
    p.write_text(text)
    return p



def test_a_heavier_car_or_faster_drive_keeps_the_paper_road(tmp_path: Path) -> None:
    """A copied scenario's [calibration] is computed on the paper's car at 20 m/s, so a
    heavier car or another speed is evaluated on the paper's road (Gd(n0) 1.659e-5 m^3), not
    on a road rescaled to give that car the paper's passive x90 (1.737e-5 and 1.551e-5 were
    printed before)."""
    from halfcar_tune.compute.evaluate import prepare

    paper = prepare("paper").scenario.road.gd_n0
    assert paper == pytest.approx(PAPER_GD_N0, rel=3e-4)
    heavy = _copied_paper(tmp_path, "[vehicle]\nm = 2500.0\n")
    plant = prepare(heavy)
    assert plant.scenario.vehicle.m == 2500.0
    assert plant.scenario.road.gd_n0 == pytest.approx(paper, rel=1e-12)
    assert plant.rescaling is not None and plant.rescaling.reference == "paper"
    fast = tmp_path / "fast.toml"
    fast.write_text(_copied_paper(tmp_path, "").read_text().replace("speed = 20.0",
                                                                   "speed = 30.0"))
    plant = prepare(fast)
    assert plant.scenario.road.speed == 30.0
    assert plant.scenario.road.gd_n0 == pytest.approx(paper, rel=1e-12)


def test_calibrating_on_the_scenarios_own_car_is_asked_for_explicitly(tmp_path: Path) -> None:
    """``reference = "scenario"`` calibrates on the scenario's own car and speed: the heavier
    car's road is rescaled so that its own passive x90 is the target."""
    from halfcar_tune.compute.augmented import VARIABLES
    from halfcar_tune.compute.evaluate import covariance_x90, prepare

    p = _copied_paper(tmp_path, "[vehicle]\nm = 2500.0\n", 'reference = "scenario"')
    plant = prepare(p)
    assert plant.rescaling is not None and plant.rescaling.reference == "scenario"
    assert plant.scenario.road.gd_n0 == pytest.approx(1.6929e-5, rel=3e-4)  # not 1.659e-5
    x = covariance_x90(plant.aug, np.zeros((2, 12)))[VARIABLES.index("x")]
    assert x == pytest.approx(7.7418e-3, rel=1e-9)


def test_calibration_reference_must_be_known(tmp_path: Path) -> None:
    p = _copied_paper(tmp_path, "", 'reference = "mine"')
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert str(info.value) == (f"{p}: calibration.reference must be 'paper' (the paper's car at "
                               "20 m/s) or 'scenario' (this scenario's car and speed), got "
                               "'mine'")
