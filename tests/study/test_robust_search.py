"""The search on a scenario with operating conditions: worst-case objectives, every
condition's constraints, the stored model and the CSV columns."""

from __future__ import annotations

from pathlib import Path

import pytest

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.robust import evaluate_robust, prepare_robust
from halfcar_tune.errors import StudyError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights, load_scenario
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.config import DEFAULT_BOUNDS, SearchConfig
from halfcar_tune.study.problem.objectives import OBJECTIVES, measure
from halfcar_tune.study.store.fingerprint import model_identity
from halfcar_tune.study.store.opening import study_scenario
from halfcar_tune.study.tables.results import condition_columns, trials_frame
from tests.helpers import paper_text_without_buildable

PAPER = paper_text_without_buildable()  # the mechanics, without the buildability limits
TWO = """
[[conditions]]
name = "fast-loaded.v1"
road = { speed = 30.0 }
vehicle = { m_p1 = 175.0, m_p2 = 175.0 }
"""


def _file(tmp_path: Path, name: str, conditions: str) -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(PAPER.replace('name = "paper"', f'name = "{name}"') + conditions)
    return p


def test_a_study_on_a_nominal_copy_equals_the_nominal_study(tmp_path: Path) -> None:
    """The second condition is the nominal again: every trial's weights equal the nominal
    study's exactly, its objectives, (renamed) constraints and x90 to 1e-9 relative (the
    nominal design's fast modal covariance and the general one agree to rounding)."""
    url = f"sqlite:///{tmp_path / 's.db'}"
    copy = _file(tmp_path, "copy", "[[conditions]]\nname = 'again'\n")
    nominal = tune(30, _file(tmp_path, "nom", ""), storage=url, study_name="n",
                   refine=False).study
    robust = tune(30, copy, storage=url, study_name="r", refine=False).study
    assert len(nominal.trials) == len(robust.trials) == 30
    for a, b in zip(nominal.trials, robust.trials, strict=True):
        assert a.params == b.params
        assert b.values == pytest.approx(a.values, rel=1e-9, abs=0)
        assert b.constraints == pytest.approx({f"{c}:{k}": v for c in ("nominal", "again")
                                               for k, v in a.constraints.items()},
                                              rel=1e-9, abs=1e-12)
        assert b.user_attrs["x90"] == pytest.approx(a.user_attrs["x90"], rel=1e-9, abs=0)
        per = b.user_attrs["x90_conditions"]
        assert per["again"] == pytest.approx({v: a.user_attrs["x90"][v] for v in (
            *TABLE3_VARIABLES, "tyre1", "tyre2")}, rel=1e-9, abs=0)


@pytest.mark.parametrize("mode", ["pareto", "penalty"])
def test_robust_study_objectives_constraints_and_columns(tmp_path: Path, mode: str) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}"
    path = _file(tmp_path, "two", TWO)
    study = tune(24, path, storage=url, study_name="r", mode=mode).study  # 3 refinements
    first = study.trials[0]
    assert first.user_attrs["warm_start"] == "paper Table 5"
    m = measure(prepare(path), "adm", Weights())
    assert set(first.constraints) == {f"{c}:{v}" for c in ("nominal", "fast-loaded.v1")
                                      for v in TABLE3_VARIABLES}
    assert first.constraints == pytest.approx(m.constraints, rel=1e-12)
    objectives = (first.values if mode == "pareto"
                  else [first.user_attrs["objectives"][k] for k in OBJECTIVES])
    assert objectives == pytest.approx([m.comfort, m.handling, m.force], rel=1e-12)
    ev = evaluate_robust(None, "adm", path)
    assert first.user_attrs["x90"] == pytest.approx(ev.worst_x90, rel=1e-12)
    trials = trials_frame(study)
    assert list(trials.columns[-len(condition_columns(ev.names)):]) == condition_columns(
        ev.names)
    row = trials.iloc[0]
    assert row["fast-loaded.v1:x90_f1"] == pytest.approx(ev.by_condition["fast-loaded.v1"]["f1"],
                                                      rel=1e-12)
    assert row["worst_comfort"] == m.worst_condition["comfort"]
    # the refined trials keep every condition's limits
    refined = trials[trials["refined_from"].notna()]
    assert len(refined) >= 1 and refined["feasible"].all()
    for _, r in refined.iterrows():
        for c in ev.names:
            for v in TABLE3_VARIABLES:
                assert r[f"{c}:x90_{v}"] <= getattr(load_scenario(path).limits, v)


def test_the_stored_model_holds_the_conditions(tmp_path: Path) -> None:
    """The identity of a robust study names every condition's resolved values, a resume on
    changed conditions is refused naming the field, the rebuilt scenario evaluates alike,
    and a nominal scenario's identity has no condition key (old studies open as before)."""
    url = f"sqlite:///{tmp_path / 's.db'}"
    path = _file(tmp_path, "two", TWO)
    study = tune(22, path, storage=url, study_name="r", refine=False).study
    model = study.user_attrs["model"]
    assert model["conditions"] == ["nominal", "fast-loaded.v1"]
    assert model["condition.fast-loaded.v1.road.speed"] == 30.0
    assert model["condition.fast-loaded.v1.road.gd_n0"] == prepare(path).scenario.road.gd_n0
    assert model["condition.fast-loaded.v1.vehicle.m_p1"] == 175.0
    path.write_text(path.read_text().replace("speed = 30.0", "speed = 35.0"))
    with pytest.raises(StudyError, match=r"another model: condition\.fast-loaded\.v1\.road\.speed"
                       r"=30 there, 35 in this scenario"):
        tune(22, path, storage=url, study_name="r", refine=False)
    rebuilt = prepare_robust(study_scenario(study))
    assert rebuilt.names == ("nominal", "fast-loaded.v1")
    a = evaluate_robust(None, "adm", rebuilt.nominal.scenario)
    path.write_text(path.read_text().replace("speed = 35.0", "speed = 30.0"))
    b = evaluate_robust(None, "adm", path)
    for x, y in zip(a.x90, b.x90, strict=True):
        assert x == pytest.approx(y, rel=1e-12)
    dists = SearchConfig(scenario=load_scenario("paper"), study_name="p").distributions
    nominal = model_identity(prepare("paper"), dists)
    assert not any(k.startswith("condition") for k in nominal)
    assert nominal["bounds.w_x"] == list(DEFAULT_BOUNDS)
    assert set(VARIABLES) >= set(TABLE3_VARIABLES)
