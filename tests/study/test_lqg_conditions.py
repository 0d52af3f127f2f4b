"""The sampled LQG controller on operating conditions (issue 28 item 3): each condition's car
runs the controller of the nominal car scheduled on that condition's speed, measured on the
condition's own sampled plant; the trial holds the worst case and every condition's
constraints."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.robust import prepare_robust
from halfcar_tune.errors import EvaluationError
from halfcar_tune.model.scenario import load_scenario
from halfcar_tune.study.problem import objectives

SCENARIO = Path(__file__).parents[1] / "data" / "sensors-conditions.toml"


@pytest.fixture(scope="module")
def robust_plant():
    return prepare(load_scenario(SCENARIO))


def test_each_condition_is_its_own_loop_and_the_trial_its_worst(robust_plant) -> None:
    """Table 5's LQG controller on the three conditions: the nominal condition's measures
    are paper-sensors' own (1e-12); the 15 m/s condition's are the controller designed at
    15 m/s (the schedule) on the 15 m/s car, built here from the pieces; the objectives are
    the worst condition's, every constraint is there under its condition's name."""
    w = robust_plant.scenario.weights
    m = objectives.measure(robust_plant, "adm", w, controller="lqg")
    assert set(m.conditions) == {"v20-base", "v15-base", "v25-heavy"}
    nominal = objectives.measure(prepare("paper-sensors"), "adm", w, controller="lqg")
    assert m.conditions["v20-base"].comfort == pytest.approx(nominal.comfort, rel=1e-12)
    assert m.conditions["v20-base"].constraints == pytest.approx(nominal.constraints,
                                                                 rel=1e-9, abs=1e-12)
    rp = prepare_robust(robust_plant)
    p15 = rp.plants[rp.names.index("v15-base")]
    s = robust_plant.scenario
    at15 = prepare(replace(s, road=replace(s.road, speed=15.0), calibration=None,
                           conditions=None))
    ctrl = objectives.lqg_controller(at15, "adm", w)
    own = objectives.measure_lqg_controller(p15, objectives.sampled_plant(p15),
                                            replace(ctrl, plain=False))
    assert m.conditions["v15-base"].comfort == pytest.approx(own.comfort, rel=1e-9)
    for k in objectives.OBJECTIVES:
        assert getattr(m, k) == max(getattr(c, k) for c in m.conditions.values())
    for c, cm in m.conditions.items():
        for name, v in cm.constraints.items():
            assert m.constraints[f"{c}:{name}"] == v
    assert m.x90["f1"] == max(c.x90["f1"] for c in m.conditions.values())


def test_an_unstable_condition_is_named(tmp_path: Path) -> None:
    """Table 5's LQG controller is unstable with 175 kg on each seat (its filter's model is
    100 kg lighter per seat: spectral radius 1.001): the measure fails naming the condition,
    as the trial's fail reason will."""
    text = SCENARIO.read_text().replace('vehicle = { m_p1 = 82.5, m_p2 = 82.5 }',
                                        'vehicle = { m_p1 = 175.0, m_p2 = 175.0 }')
    path = tmp_path / "heavy.toml"
    path.write_text(text)
    plant = prepare(load_scenario(path))
    with pytest.raises(EvaluationError, match=r"^condition 'v25-heavy': the sampled loop is "
                                              r"unstable"):
        objectives.measure(plant, "adm", plant.scenario.weights, controller="lqg")


def test_the_refinement_gradient_leaves_conditions_to_forward_differences(robust_plant
                                                                          ) -> None:
    with pytest.raises(EvaluationError, match="one condition"):
        objectives.measure_lqg_sensitivity(robust_plant, "adm", robust_plant.scenario.weights)


@pytest.mark.slow
def test_an_lqg_study_on_conditions_and_its_report_view(tmp_path: Path) -> None:
    """A short LQG run on the three conditions stores every condition's constraints; the
    report's view across the conditions shows each design's sampled controller, its ratios
    those of the trial's own per-condition x90 (1e-9)."""
    import numpy as np

    from halfcar_tune.model.scenario import TABLE3_VARIABLES
    from halfcar_tune.study.engine.search import tune
    from halfcar_tune.study.views.robust_view import collect_robust_view

    plant = prepare(load_scenario(SCENARIO))
    r = tune(trials=10, scenario=load_scenario(SCENARIO), refine=False, verify=False,
             storage=f"sqlite:///{tmp_path / 's.db'}", study_name="lc")
    done = [t for t in r.study.trials if t.state.name == "COMPLETE"]
    assert done
    names = {c.split(":")[0] for c in done[0].constraints}
    assert names == {"v20-base", "v15-base", "v25-heavy"}
    view = collect_robust_view(r.study, plant, "adm", "raw", controller="lqg")
    assert view.designs[0].label == "Table 5 ADM"
    assert all(d.label != "nominal best" for d in view.designs)
    m = objectives.measure(plant, "adm", plant.scenario.weights, controller="lqg")
    limits = plant.scenario.limits.as_dict()
    want = np.array([[m.conditions[c].x90[v] / limits[v] for v in TABLE3_VARIABLES]
                     for c in view.conditions])
    np.testing.assert_allclose(view.designs[0].ratios, want, rtol=1e-9)
