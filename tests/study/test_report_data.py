"""The report's data, collected in the study layer: typed, frozen, and the same numbers the
engine gives."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import covariance_x90, make_design, prepare
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.errors import StudyError
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.views.report_data import ReportData, collect_report_data


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> ReportData:
    url = f"sqlite:///{tmp_path_factory.mktemp('rd') / 's.db'}"
    return collect_report_data(tune(30, storage=url, study_name="rd").study, seed=1,
                               duration=30.0)


def test_report_data_is_frozen(data: ReportData) -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        data.seed = 2  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        data.chosen[0].label = "x"  # type: ignore[misc]


def test_designs_carry_weights_gains_and_x90(data: ReportData) -> None:
    plant = prepare("paper")
    assert [d.label for d in data.designs] == [
        "passive", "Table 5 CM", "Table 5 ADM", "best comfort", "best handling",
        "best force", "knee point"]
    passive = data.designs[0]
    assert passive.weights is None and not passive.gain.any()
    trials = data.trials.set_index("number")
    for d in data.designs:
        np.testing.assert_allclose(covariance_x90(plant.aug, d.gain),
                                   [d.x90[v] for v in VARIABLES], rtol=1e-9)
        if d.trial is not None:
            assert d.name == f"{d.label} #{d.trial}"
            assert d.weights is not None
            if isinstance(d.weights, GainSpec):  # a gain design: its gain is its record's
                assert trials.loc[d.trial, "weighting"] == "gain"
                np.testing.assert_array_equal(d.gain, d.weights.K)
                continue
            assert d.weights.as_dict() == {n: trials.loc[d.trial, f"w_{n}"]
                                           for n in d.weights.as_dict()}
            np.testing.assert_array_equal(d.gain, make_design(plant, "adm", d.weights).K)
    best = min(data.front["comfort"])
    assert data.chosen[0].objectives["comfort"] == best == data.best_feasible_comfort


def test_counts_and_static_deflections(data: ReportData) -> None:
    c = data.counts
    assert c.complete == 30 and c.failed == 0 and c.pareto == len(data.front)
    assert c.feasible == int(data.trials["feasible"].sum())
    assert data.static_tyre_deflection == pytest.approx({"tyre1": 0.11468, "tyre2": 0.09593},
                                                        abs=1e-5)


def test_time_histories_and_responses_show_passive_adm_and_best_comfort(data: ReportData
                                                                        ) -> None:
    names = ["passive", "Table 5 ADM", f"best comfort #{data.chosen[0].trial}"]
    assert list(data.time_histories) == names
    assert list(data.responses.responses) == names
    run = data.time_histories["Table 5 ADM"]
    assert {"travel1", "travel2", "f1_cmd"} <= set(run.outputs)
    assert run.t[-1] == pytest.approx(30.0 + run.settle, abs=0.01)
    assert run.t[1] - run.t[0] == pytest.approx(2e-3, rel=0.01)  # 4 steps of 0.5 ms
    # with the car's nonlinearities: the exerted force never passes max_force
    for f, fmax in zip(("f1", "f2"), run.hardware.max_force, strict=True):
        assert np.nanmax(np.abs(run.outputs[f])) <= fmax * (1 + 1e-12)
    # one road under all three: passive's tyre deflections differ from ADM's, its times not
    np.testing.assert_array_equal(run.t, data.time_histories["passive"].t)
    assert data.events is not None and list(data.events.runs) == names
    assert data.events.event.kind == "step"
    # the response of passive at 0.1 Hz: the body follows the road, |H(xt1)| near 1
    h = data.responses.responses["passive"]["xt1"]
    assert abs(h[0]) == pytest.approx(1.0, abs=0.05)


def test_road_spectrum_follows_its_sampled_psd(data: ReportData) -> None:
    sp = data.road_spectrum
    assert sp.spacing == pytest.approx(20.0 * 2e-3, rel=0.01)
    assert sp.nyquist == pytest.approx(0.5 / sp.spacing)
    assert sp.length == pytest.approx(20_000.0, rel=1e-3)
    for lo, hi in ((0.05, 0.5), (0.5, 2.83), (2.83, 8.0), (8.0, sp.nyquist)):
        band = (sp.n >= lo) & (sp.n < hi)
        assert sp.measured[band].mean() / sp.sampled[band].mean() == pytest.approx(1, abs=0.08)
    top = np.argmin(abs(sp.n - sp.nyquist))
    assert sp.sampled[top] / sp.target[top] == pytest.approx(math.pi**2 / 4, rel=0.02)


def test_a_study_without_complete_trial_is_refused(tmp_path) -> None:
    import optuna

    study = optuna.create_study(storage=f"sqlite:///{tmp_path / 'e.db'}", study_name="e")
    with pytest.raises(StudyError, match="has no complete trial"):
        collect_report_data(study)
