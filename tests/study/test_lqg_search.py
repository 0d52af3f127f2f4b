"""The search of the sampled LQG designs (``--controller lqg``, issue 19 item 5)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from optuna.trial import TrialState

from halfcar_tune.compute.design import Design
from halfcar_tune.compute.evaluate import evaluate_design, make_design, prepare
from halfcar_tune.compute.lqg_statistics import evaluate_lqg
from halfcar_tune.compute.robust_lqg import structured_lqg_design
from halfcar_tune.compute.sampled import sample_plant
from halfcar_tune.errors import EvaluationError, ParameterError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights, load_scenario
from halfcar_tune.study.engine.refine import LQG_REFINE_MAX, refine_budget
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.problem.config import SearchConfig, default_study_name
from halfcar_tune.study.store.fingerprint import model_identity
from halfcar_tune.study.yardsticks.sensor_bounds import sensor_bounds
from tests.helpers import cli

SCENARIO = "paper-sensors"


def _url(tmp_path: Path, name: str = "s.db") -> str:
    return f"sqlite:///{tmp_path / name}"


def _weights(params: dict[str, float]) -> Weights:
    return Weights(**{n: params[f"w_{n}"] for n in TABLE3_VARIABLES})


def _reference_x90(params: dict[str, float], *, via_design: bool = False) -> dict[str, float]:
    """``evaluate_lqg`` of the weights' LQG controller, built here from the public pieces:
    the scenario's sampled plant (no Wk filters, raw comfort), its ``[lqg]`` structure and
    the weights' problem
    (Bryson's rule, :func:`~halfcar_tune.study.problem.objectives.lqg_problem`), or with
    ``via_design`` the continuous design's problem (equal to rounding)."""
    plant = prepare(load_scenario(SCENARIO))
    s = plant.scenario
    assert s.sensors is not None
    sp = sample_plant(plant, s.sensors, actuator_bandwidth=s.actuator.bandwidth, wk=False)
    w = _weights(params)
    prob = objectives.lqg_problem(plant, "adm", w)
    d = make_design(plant, "adm", w)
    assert d.problem is not None
    for a, b in ((prob.Q, d.problem.Q), (prob.R, d.problem.R), (prob.N, d.problem.N)):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13 * np.abs(b).max())
    # the scenario's controller: its [lqg] structure on the weights' problem
    return evaluate_lqg(sp, structured_lqg_design(sp, d.problem if via_design else prob,
                                                  s.lqg)).x90


def test_controller_defaults_and_names() -> None:
    s = load_scenario(SCENARIO)
    assert SearchConfig(scenario=s, study_name="x").controller == "lqg"
    assert SearchConfig(scenario=s, study_name="x", controller="state").controller == "state"
    assert SearchConfig(scenario=load_scenario("paper"), study_name="x").controller == "state"
    with pytest.raises(ParameterError, match=r"\[sensors\]"):
        SearchConfig(scenario=load_scenario("paper"), study_name="x", controller="lqg")
    with pytest.raises(ParameterError, match="unknown value"):
        SearchConfig(scenario=s, study_name="x", controller="pid")
    assert default_study_name(SCENARIO, "adm", "pareto") == "paper-sensors-adm-pareto"
    assert (default_study_name(SCENARIO, "adm", "pareto", "wk", "lqg")
            == "paper-sensors-adm-pareto-wk-lqg")
    assert refine_budget(200, "lqg") == LQG_REFINE_MAX
    assert refine_budget(200) == 100


def test_identity_differs_between_state_and_lqg() -> None:
    s = load_scenario(SCENARIO)
    plant = prepare(s)
    dists = SearchConfig(scenario=s, study_name="x").distributions
    state = model_identity(plant, dists)
    lqg = model_identity(plant, dists, "lqg")
    assert "controller" not in state  # a state identity is what it was before lqg existed
    assert state["actuator.bandwidth"] is None and state["stops.travel1"] is not None
    assert lqg["controller"] == "lqg" and lqg["actuator.bandwidth"] is None
    # the hardware in both; the LQG identity adds the controller's [lqg] structure
    assert {k: v for k, v in lqg.items() if k != "controller" and not k.startswith("lqg.")} \
        == state
    assert lqg["lqg.recovery_force"] == s.lqg.recovery_force
    assert not any(k.startswith("lqg.") for k in state)


def test_lqg_measure_names_and_no_exact_gradient() -> None:
    """The LQG trial has the state trial's constraint names (buildability ones included, on a
    scenario with ``[buildable]``), and ``measure_sensitivity`` declines it."""
    import dataclasses

    from halfcar_tune.model.buildable import Buildable

    s = load_scenario(SCENARIO)
    s = dataclasses.replace(s, buildable=Buildable(min_damping=0.05, step_height=0.05,
                                                   noise_force=100.0,
                                                   saturation_probability=0.01))
    plant = prepare(s)
    w = s.weights
    m_state = objectives.measure(plant, "adm", w)
    m_lqg = objectives.measure(plant, "adm", w, controller="lqg")
    # the same names, but for the offsets: of the LQG's sensors, of the state gain's heights
    def common(c: dict[str, float]) -> list[str]:
        return [k for k in c if not k.startswith("offset_force:")]

    assert common(m_lqg.constraints) == common(m_state.constraints)
    assert {k.split(":")[1] for k in m_lqg.constraints if k.startswith("offset_force:")} \
        == set(plant.scenario.sensors.names)
    assert "damping" in m_lqg.constraints and "step_force:f1" in m_lqg.constraints
    assert all(math.isfinite(v) for v in m_lqg.constraints.values())
    sens = objectives.measure_sensitivity(plant, "adm", w)
    assert list(sens.constraints) == list(m_state.constraints)
    with pytest.raises(EvaluationError, match="forward differences"):
        objectives.measure_sensitivity(plant, "adm", w, controller="lqg")


def test_lqg_trials_store_the_sampled_loop_statistics(tmp_path: Path) -> None:
    r = tune(trials=30, scenario=SCENARIO, refine=False, storage=_url(tmp_path))
    study = r.study
    assert study.study_name == "paper-sensors-adm-pareto-lqg"
    assert study.user_attrs["model"]["controller"] == "lqg"
    complete = [t for t in study.get_trials() if t.state == TrialState.COMPLETE]
    assert len(complete) == 30
    for t in complete:
        ref = _reference_x90(t.params)
        for v in TABLE3_VARIABLES:
            assert t.user_attrs["x90"][v] == pytest.approx(ref[v], rel=1e-10, abs=0)
        # the continuous design's problem, equal to rounding, gives gains equal to 1e-11 but
        # x90 only to 1e-3: evaluate_lqg's covariance over [truth, estimate] cancels (the
        # estimate is close to the truth), measured up to 6e-5 relative on random weights
        alt = _reference_x90(t.params, via_design=True)
        for v in TABLE3_VARIABLES:
            assert t.user_attrs["x90"][v] == pytest.approx(alt[v], rel=1e-3, abs=0)
        lim = load_scenario(SCENARIO).limits.as_dict()
        assert t.constraints["xp1_acc"] == pytest.approx(ref["xp1_acc"] / lim["xp1_acc"] - 1,
                                                         rel=1e-9, abs=1e-12)
        assert t.values[0] == pytest.approx(
            max(ref["xp1_acc"] / lim["xp1_acc"], ref["xp2_acc"] / lim["xp2_acc"]), rel=1e-10)


def test_state_controller_on_sensors_scenario_is_state_feedback(tmp_path: Path) -> None:
    r = tune(trials=25, scenario=SCENARIO, refine=False, verify=False, controller="state",
             storage=_url(tmp_path))
    assert r.study.study_name == "paper-sensors-adm-pareto"
    assert "controller" not in r.study.user_attrs["model"]
    plant = prepare(load_scenario(SCENARIO))
    complete = [t for t in r.study.get_trials() if t.state == TrialState.COMPLETE]
    assert len(complete) == 25
    for t in complete:
        d: Design = make_design(plant, "adm", _weights(t.params))
        ref = evaluate_design(plant, d).x90
        for v in TABLE3_VARIABLES:
            assert t.user_attrs["x90"][v] == pytest.approx(ref[v], rel=1e-10, abs=0)


def test_state_study_is_not_resumed_as_lqg(tmp_path: Path) -> None:
    from halfcar_tune.errors import StudyError

    url = _url(tmp_path)
    tune(trials=3, scenario=SCENARIO, refine=False, verify=False, controller="state",
         storage=url, study_name="same")
    with pytest.raises(StudyError, match="controller"):
        tune(trials=3, scenario=SCENARIO, refine=False, storage=url, study_name="same")


def test_unstable_sampled_loop_is_a_failed_trial(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """A sampled loop that the evaluation finds unstable is a FAIL trial with that reason,
    beside complete trials (the evaluation is made to fail above xp1_acc = 10: with the
    discrete LQR and a Kalman filter the loop is stable by construction, and the numerical
    failures the search box once reached at weights of 1e13 are gone)."""
    real = objectives.evaluate_lqg

    def failing(sp, ctrl):
        if ctrl_weights[-1] > 10.0:
            raise EvaluationError("the sampled loop is unstable (spectral radius 1.02 at "
                                  "500 Hz)")
        return real(sp, ctrl)

    ctrl_weights: list[float] = []
    real_problem = objectives.lqg_problem

    def problem(plant, method, weights):
        ctrl_weights.append(weights.xp1_acc)
        return real_problem(plant, method, weights)

    monkeypatch.setattr(objectives, "evaluate_lqg", failing)
    monkeypatch.setattr(objectives, "lqg_problem", problem)
    r = tune(trials=30, scenario=SCENARIO, refine=False, sampler="random",
             storage=_url(tmp_path))
    trials = r.study.get_trials()
    failed = [t for t in trials if t.state == TrialState.FAIL]
    assert failed and sum(t.state == TrialState.COMPLETE for t in trials) == 30
    for t in failed:
        assert t.user_attrs["fail_reason"].startswith("the sampled loop is unstable")
        assert t.params["w_xp1_acc"] > 10.0


@pytest.mark.slow
def test_refinement_runs_on_lqg(tmp_path: Path) -> None:
    """Forward-difference refinement of LQG designs: every refined trial is feasible and
    improves on its start (the comfort task on comfort; a hypervolume task adds more to the
    front than its start). The gain task is off: tests/study/test_lqg_gain.py runs it."""
    r = tune(trials=24, scenario=SCENARIO, refine=True, gain_refine=False,
             storage=_url(tmp_path))
    trials = {t.number: t for t in r.study.get_trials()}
    refined = [t for t in trials.values() if "refine_kind" in t.user_attrs]
    assert 1 <= len(refined) <= refine_budget(24, "lqg")
    for t in refined:
        assert all(v <= 0 for v in t.constraints.values())
    comfort = [t for t in refined if t.user_attrs["refine_kind"] == "comfort"]
    assert comfort
    start = trials[comfort[0].user_attrs["refined_from"]]
    # 0.658 from 0.741 (seed 0, every [robustness] limit held; 0.345 from 0.585 without)
    assert comfort[0].values[0] < 0.95 * start.values[0]
    # the refined design is the LQG controller of its weights
    ref = _reference_x90(comfort[0].params)
    assert comfort[0].user_attrs["x90"]["xp1_acc"] == pytest.approx(ref["xp1_acc"], rel=1e-10)
    assert np.isfinite(comfort[0].values).all()


@pytest.mark.slow
def test_cli_run_lqg(tmp_path: Path) -> None:
    import os

    from tests.helpers import ROOT

    env = {k: v for k, v in os.environ.items() if k != "HALFCAR_NO_VERIFY"}  # verified
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    p = cli("run", "--scenario", SCENARIO, "--trials", "30", "--no-refine", "--no-report",
            "--storage", _url(tmp_path), "--out", str(tmp_path / "out"), "--quiet", env=env)
    assert p.returncode == 0, p.stderr
    assert "controller lqg" in p.stdout
    assert "study paper-sensors-adm-pareto-lqg" in p.stdout
    assert "verified in time domain as they run on the car" in p.stdout
    assert "30 complete" in p.stdout
    assert (tmp_path / "out" / "trials.csv").exists()
    # the ladder of the information (issue 19 item 6); no LMI bound under HALFCAR_NO_BOUND
    m = re.search(r"the ladder: sampled state feedback ([0-9.]+) .*<= output-feedback bound "
                  r"([0-9.]+) .*<= best LQG design ([0-9.]+)", p.stdout)
    assert m, p.stdout
    state, of, best = map(float, m.groups())
    assert state <= of <= best
    trials = pd.read_csv(tmp_path / "out" / "trials.csv")
    assert best == pytest.approx(trials.loc[trials["feasible"], "comfort"].min(), rel=1e-4)
    b = sensor_bounds(prepare(SCENARIO))
    assert b is not None
    assert of == pytest.approx(b.sensors.comfort, rel=1e-4)
    assert "what each step costs: the sensors' noise and what they miss" in p.stdout


@pytest.fixture
def session_bound_cache():
    """The session's bound cache (a temporary file, see conftest) restored afterwards:
    ``bound`` writes paper's LMI bound into it, which later tests that expect no cached bound
    for paper's plant (test_cli_robust's run on conditions) would read."""
    from tests.helpers import restored_bound_cache

    with restored_bound_cache() as path:
        yield path


@pytest.mark.slow
def test_cli_bound_on_sensors_scenario_gives_the_ladder_of_information(
        capsys, session_bound_cache) -> None:
    """``bound`` on paper-sensors: the LMI bound (continuous, whole state) <= the sampled
    state-feedback bound <= the output-feedback bound, in the JSON and the text."""
    import json

    from halfcar_tune.cli import main

    assert main(["bound", "--scenario", SCENARIO, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    lmi = data["comfort"]
    st = data["sensor_bounds"]["sampled_state"]["comfort"]
    of = data["sensor_bounds"]["output_feedback"]["comfort"]
    assert lmi <= st * (1 + 1e-4) and st <= of
    assert of < 1.5 * st  # the sensors cost something, not everything
    # the sampled bounds hold the buildability caps too (paper's: travel, tyre, saturation)
    caps = data["sensor_bounds"]["caps"]
    assert set(caps) == {"travel1", "travel2", "tyre1", "tyre2", "f1", "f2"}
    assert caps["f1"] == pytest.approx(1.6448536 * 500 / 2.5758293, rel=1e-6)
    assert data["sensor_bounds"]["sensors"][0] == "travel1"
    assert main(["bound", "--scenario", SCENARIO]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1].startswith("sampled at 500 Hz with 1 sample(s) of delay, any controller of "
                              "its 7 sensors")
    assert f"reaches at best {of:.5g}" in out[-1]


def test_an_lqg_study_reads_back_as_undamaged(tmp_path: Path) -> None:
    """An LQG study (raw comfort: the Wk responses are not computed) passes the stored-study
    check, so report and export can read it. Failed on the main of 2026-12-17: the trials
    stored NaN for xp1_acc_wk and xp2_acc_wk, and every reader refused the study as
    damaged."""
    from halfcar_tune.study.store.stored import check_study

    r = tune(trials=4, scenario=SCENARIO, refine=False, storage=_url(tmp_path))
    check_study(r.study)
    t = r.study.get_trials()[0]
    assert "xp1_acc_wk" not in t.user_attrs["x90"]
    assert t.user_attrs["x90"]["xp1_acc"] > 0


def test_a_tampered_controller_attribute_is_one_clear_error(tmp_path: Path) -> None:
    from halfcar_tune.errors import StudyError
    from halfcar_tune.study.store.opening import study_controller

    r = tune(trials=2, scenario=SCENARIO, refine=False, storage=_url(tmp_path))
    assert study_controller(r.study) == "lqg"
    model = dict(r.study.user_attrs["model"])
    model["controller"] = "__import__('os')"
    r.study.set_user_attr("model", model)
    with pytest.raises(StudyError, match=r"attribute model.controller is .*not state or lqg"):
        study_controller(r.study)


def _sensors_scenario_file(tmp_path: Path, **sensors: object) -> Path:
    text = (Path(__file__).parents[2] / "halfcar_tune" / "scenarios"
            / "paper-sensors.toml").read_text()
    for key, value in sensors.items():
        text = re.sub(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.M)
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(("rate", "message"), [
    (10, "sensors.sample_rate 10 Hz is below twice the highest closed-loop frequency"),
    (20, "sensors.sample_rate 20 Hz: no steady-state Kalman filter of these sensors exists"),
])
def test_a_rate_no_sampled_design_can_run_at_is_one_line_exit_2(tmp_path: Path, rate: int,
                                                                 message: str) -> None:
    """Failed on the main of 2026-12-17: at 20 Hz the run stored 51 failed trials (the Kalman
    filter's Riccati equation failed) before it stopped, at 10 Hz as many. Now both are
    refused before any study is made."""
    path = _sensors_scenario_file(tmp_path, sample_rate=rate)
    p = cli("run", "--scenario", str(path), "--trials", "5", "--no-report", "--quiet",
            "--storage", _url(tmp_path), "--out", str(tmp_path / "out"))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert not (tmp_path / "s.db").exists()
