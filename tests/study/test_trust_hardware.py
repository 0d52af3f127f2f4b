"""Issue 26, items 1-3: a verdict is never shown for hardware other than the one it was made on,
and the report and ``verify --study-name`` simulate the study's own hardware."""

from __future__ import annotations

from dataclasses import replace

import optuna
import pytest

from halfcar_tune.errors import StudyError
from halfcar_tune.model.buildable import Buildable
from halfcar_tune.model.hardware import Actuator, Stops
from halfcar_tune.model.scenario import load_scenario
from halfcar_tune.study.tables.results import trials_frame
from halfcar_tune.study.verification import front as vf

SCENARIO = replace(load_scenario("paper"), buildable=Buildable())
"""The default scenario (with its ``[stops]``) without its buildability limits."""
LAGGED = replace(SCENARIO, actuator=Actuator(max_force=500.0, bandwidth=0.5))
"""The same car with a 0.5 Hz actuator lag (issue 26's ``bandwidth = 0.5``)."""


@pytest.fixture
def study(tmp_path) -> optuna.Study:
    from halfcar_tune.study.engine.search import tune

    return tune(trials=21, scenario=SCENARIO, refine=False, verify=False,
                storage=f"sqlite:///{tmp_path / 's.db'}", study_name="h").study


@pytest.mark.parametrize("changed", [
    LAGGED,
    replace(SCENARIO, stops=Stops(travel1=0.03, travel2=0.03)),
    replace(SCENARIO, stops=None),
    replace(SCENARIO, actuator=Actuator(max_force=300.0)),
], ids=["bandwidth", "stops", "no-stops", "max_force"])
def test_a_resume_on_other_hardware_is_refused(study, tmp_path, changed) -> None:
    """The study's identity holds its hardware: a resume on another actuator or other stops
    is refused, naming the field, instead of reusing verdicts made on the old car."""
    from halfcar_tune.study.engine.search import tune

    with pytest.raises(StudyError, match=r"another model: (actuator|stops)\."):
        tune(trials=22, scenario=changed, refine=False, verify=False,
             storage=f"sqlite:///{tmp_path / 's.db'}", study_name="h")


def test_a_verdict_of_other_hardware_is_not_a_pass(study) -> None:
    """A ``verify:<trial>`` verdict made on other hardware (or by an older version, which
    recorded none) is not read as the trial's verdict: the trial shows as not verified."""
    n = next(t.number for t in study.get_trials() if vf.is_feasible(t))
    study.set_user_attr(f"{vf.VERIFY_PREFIX}{n}", {"passes": True, "reasons": []})
    row = trials_frame(study).set_index("number").loc[n]
    assert row["verified"] == ""
    assert vf.read_verdicts(study.user_attrs) == {}
    basis = vf.verdict_basis(study.user_attrs["model"])
    study.set_user_attr(f"{vf.VERIFY_PREFIX}{n}", {"passes": True, "reasons": [],
                                                    "basis": basis})
    assert trials_frame(study).set_index("number").loc[n]["verified"] == "pass"


def test_an_older_study_adopts_its_hardware_and_forgets_its_verdicts(study, tmp_path) -> None:
    """A study made before identities held the hardware (its model without the hardware
    fields) is resumed on its scenario: the hardware is recorded, and its old verdicts are
    not read."""
    from halfcar_tune.study.engine.search import tune
    from halfcar_tune.study.store.fingerprint import HARDWARE_KEYS, records_hardware

    old = {k: v for k, v in study.user_attrs["model"].items() if k not in HARDWARE_KEYS}
    study.set_user_attr("model", old)
    n = next(t.number for t in study.get_trials() if vf.is_feasible(t))
    study.set_user_attr(f"{vf.VERIFY_PREFIX}{n}", {"passes": True, "reasons": []})
    r = tune(trials=21, scenario=SCENARIO, refine=False, verify=False,
             storage=f"sqlite:///{tmp_path / 's.db'}", study_name="h")
    model = r.study.user_attrs["model"]
    assert records_hardware(model)
    assert model["stops.travel1"] == 0.08 and model["actuator.max_force"] == 500.0
    assert trials_frame(r.study).set_index("number").loc[n]["verified"] == ""


def test_the_rebuilt_scenario_has_the_studys_hardware(tmp_path) -> None:
    """``study_scenario`` rebuilds the ``[actuator]`` and ``[stops]`` the study was made on."""
    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.study.store.fingerprint import model_identity, scenario_from_identity

    stiff = replace(LAGGED, stops=Stops(travel1=0.05, travel2=0.06, stiffness=2e5))
    rebuilt = scenario_from_identity(model_identity(prepare(stiff), {}), name="x")
    assert rebuilt.actuator == Actuator(max_force=500.0, bandwidth=0.5)
    assert rebuilt.stops == Stops(travel1=0.05, travel2=0.06, stiffness=2e5)
    assert scenario_from_identity(model_identity(prepare(replace(SCENARIO, stops=None)), {}),
                                  name="x").stops is None
