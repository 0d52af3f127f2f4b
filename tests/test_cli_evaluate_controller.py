"""Issue 26 item 18: ``evaluate --scenario paper-sensors`` evaluates the scenario's
controller (the sampled LQG of its [sensors]) and says which controller it evaluated. Failed
on 0fb6274: it silently gave the continuous state-feedback figures."""

from __future__ import annotations

import json

import pytest

from halfcar_tune.cli.app import main
from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.study.problem.objectives import measure


@pytest.fixture(scope="module")
def sensors_x90():
    plant = prepare("paper-sensors")
    w = plant.scenario.weights
    return (measure(plant, "adm", w, controller="lqg").x90,
            measure(plant, "adm", w, controller="state").x90)


def _row(out: str, name: str) -> float:
    line = next(ln for ln in out.splitlines() if ln.split()[:1] == [name])
    return float(line.split()[1])


def test_default_is_the_scenarios_lqg_and_said(capsys, sensors_x90) -> None:
    lqg, state = sensors_x90
    assert abs(lqg["xp1_acc"] / state["xp1_acc"] - 1) > 1e-3  # the two differ
    assert main(["evaluate", "--scenario", "paper-sensors"]) == 0
    out = capsys.readouterr().out
    assert "sampled LQG controller" in out
    assert _row(out, "xp1_acc") == pytest.approx(lqg["xp1_acc"], rel=1e-4)
    assert _row(out, "f1") == pytest.approx(lqg["f1"], rel=1e-4)


def test_state_feedback_on_request_and_said(capsys, sensors_x90) -> None:
    _, state = sensors_x90
    assert main(["evaluate", "--scenario", "paper-sensors", "--controller", "state",
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["controller"] == "state"
    assert data["x90"]["xp1_acc"] == pytest.approx(state["xp1_acc"], rel=1e-12)


def test_json_names_the_lqg(capsys, sensors_x90) -> None:
    lqg, _ = sensors_x90
    assert main(["evaluate", "--scenario", "paper-sensors", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["controller"] == "lqg"
    assert data["x90"]["xp1_acc"] == pytest.approx(lqg["xp1_acc"], rel=1e-12)
    assert "gain" not in data


def test_state_feedback_text_says_so(capsys) -> None:
    assert main(["evaluate", "--scenario", "paper-sensors", "--controller", "state"]) == 0
    assert "controller: continuous state feedback" in capsys.readouterr().out
