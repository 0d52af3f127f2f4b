"""Issue 26, items 1-3: a verdict is never shown for hardware other than the one it was made on,
and the report and ``verify --study-name`` simulate the study's own hardware."""

from __future__ import annotations

from dataclasses import replace

import optuna
import pytest

from halfcar_tune.errors import StudyError
from halfcar_tune.model.buildable import Buildable
from halfcar_tune.model.hardware import Actuator, Stops
from halfcar_tune.model.robustness import Robustness
from halfcar_tune.model.scenario import load_scenario
from halfcar_tune.study.tables.results import trials_frame
from halfcar_tune.study.verification import front as vf

SCENARIO = replace(load_scenario("paper"), buildable=Buildable(), robustness=Robustness())
"""The default scenario (with its ``[stops]``) without its buildability and robustness limits
(a 0.5 Hz lag leaves no design its disk margin)."""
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


@pytest.fixture
def lagged(tmp_path) -> tuple[optuna.Study, str]:
    """A study of ``paper`` (by name: a bundled one) made with a 0.5 Hz lag, and its storage."""
    from halfcar_tune.study.engine.search import tune

    storage = f"sqlite:///{tmp_path / 'l.db'}"
    return tune(trials=21, scenario=LAGGED, refine=False, verify=False, storage=storage,
                study_name="lag").study, storage


def test_the_report_simulates_what_verify_scenario_does(lagged) -> None:
    """Item 2: the report's plant is the study's car with its lag and its stops, and its
    verification of a design gives exactly the numbers ``verify`` gives on the scenario the
    study was made on (same seed, same settings)."""
    from halfcar_tune.compute.evaluate import make_design, prepare
    from halfcar_tune.study.verification.verify import verify_design
    from halfcar_tune.study.views.report_data import (
        ReportDesign,
        report_plant,
        verification_rng,
        verifications,
    )

    study, _ = lagged
    plant = report_plant(study)
    assert plant.scenario.actuator.bandwidth == 0.5
    assert plant.scenario.stops == SCENARIO.stops
    d = make_design(plant, "adm", SCENARIO.weights)
    rd = ReportDesign(label="Table 5 ADM", trial=None, method="adm", weights=SCENARIO.weights,
                      gain=d.K, x90={}, objectives={})
    from halfcar_tune.study.verification.verify import VerifySettings

    settings = VerifySettings(realisations=2, duration=5.0, events=())
    got = verifications(plant, (rd,), seed=3, settings=settings).results["Table 5 ADM"]
    want = verify_design(prepare(LAGGED), d.K, rng=verification_rng(3), label="Table 5 ADM",
                         settings=settings)
    for k, v in want.simulated_x90.items():
        assert got.simulated_x90[k] == pytest.approx(v, rel=1e-12), k
    assert got.saturated_fraction == want.saturated_fraction
    # the lag matters here: without it the car saturates far less (issue 26: 85 % vs 0.19 %)
    assert want.saturated_fraction["f1"] > 0.2


def test_an_older_study_without_hardware_is_refused_by_the_report(study) -> None:
    from halfcar_tune.study.store.fingerprint import HARDWARE_KEYS
    from halfcar_tune.study.views.report_data import report_plant

    study.set_user_attr("model", {k: v for k, v in study.user_attrs["model"].items()
                                  if k not in HARDWARE_KEYS})
    with pytest.raises(StudyError, match="hardware"):
        report_plant(study)


def test_verify_a_trial_on_the_studys_own_hardware(lagged) -> None:
    """Item 3: ``verify --study-name S --trial N`` simulates the lag the study was made with,
    not the bundled scenario's actuator of the study's name."""
    import argparse

    from halfcar_tune.cli.verify import _verify_design_of

    study, storage = lagged
    n = next(t.number for t in study.get_trials() if vf.is_feasible(t))
    args = argparse.Namespace(study_name="lag", storage=storage, trial=n, weights=None,
                              weights_file=None, scenario=None, method=None, controller=None)
    plant = _verify_design_of(args)[0]
    assert plant.scenario.actuator.bandwidth == 0.5
    assert plant.scenario.stops == SCENARIO.stops


def test_verify_refuses_another_scenarios_hardware_or_none(lagged) -> None:
    """``--scenario`` beside ``--study-name``, and a study that records no hardware, are
    refused with one line and exit status 2."""
    from halfcar_tune.study.store.fingerprint import HARDWARE_KEYS
    from tests.helpers import cli

    study, storage = lagged
    n = next(t.number for t in study.get_trials() if vf.is_feasible(t))
    base = ("verify", "--study-name", "lag", "--storage", storage, "--trial", str(n),
            "--realisations", "2", "--duration", "1", "--no-events")
    p = cli(*base, "--scenario", "paper")
    assert p.returncode == 2 and len(p.stderr.splitlines()) == 1, p.stderr
    assert "--scenario" in p.stderr
    study.set_user_attr("model", {k: v for k, v in study.user_attrs["model"].items()
                                  if k not in HARDWARE_KEYS})
    p = cli(*base)
    assert p.returncode == 2 and len(p.stderr.splitlines()) == 1, p.stderr
    assert "hardware" in p.stderr
