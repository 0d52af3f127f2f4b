"""The report of an LQG study: its sensors section (issue 19 item 8)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.model.sensors import SENSORS
from halfcar_tune.output.report import build_report
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.objectives import measure
from halfcar_tune.study.tables.results import pareto_frame, row_weights, trials_frame
from halfcar_tune.study.yardsticks.sensor_bounds import sensor_bounds

SCENARIO = "paper-sensors"


@pytest.fixture(scope="module")
def lqg_report(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("lqg-report")
    # 24 trials: the first feasible designs under every [robustness] limit are #16 and #19
    r = tune(trials=24, scenario=SCENARIO, refine=False, storage=f"sqlite:///{tmp / 's.db'}")
    out = tmp / "report"
    build_report(r.study, out, duration=5.0)
    return r.study, (out / "report.md").read_text(encoding="utf-8")


@pytest.mark.slow
def test_sensors_section_holds_the_set_the_ladder_and_the_costs(lqg_report) -> None:
    study, md = lqg_report
    assert "## The controller from the sensors (sampled LQG)" in md
    section = md.split("## The controller from the sensors (sampled LQG)")[1]
    plant = prepare(SCENARIO)
    for name, density in plant.scenario.sensors.noise:
        assert f"| {name} | {density:.3g} | {SENSORS[name].density_unit} |" in section
    b = sensor_bounds(plant)
    assert b is not None
    assert f"output-feedback bound {b.sensors.comfort:.5g}" in section
    assert f"sampled state feedback {b.state.comfort:.5g}" in section
    # every row of the cost table: the LQG comfort stored, the state comfort recomputed
    trials = trials_frame(study)
    front = pareto_frame(trials)
    rows = re.findall(r"^\| (best comfort|best handling|best force|knee point) \| (\d+) \| "
                      r"([0-9.e-]+) \| ([0-9.e-]+) \| ([+-][0-9.]+) % \|$", section, re.M)
    assert rows
    for _, trial, lqg, state, cost in rows:
        row = front[front["number"] == int(trial)].iloc[0]
        assert float(lqg) == pytest.approx(row["comfort"], rel=1e-3)
        ref = measure(plant, "adm", row_weights(row), controller="state").comfort
        assert float(state) == pytest.approx(ref, rel=1e-3)
        assert float(cost) == pytest.approx(100 * (row["comfort"] / ref - 1), abs=0.06)
    # the verification section runs the sampled controllers as on the car
    assert "## Verification on the car with its nonlinearities" in md
    assert "each the sampled LQG controller, run as on the car" in md


def test_a_state_study_has_no_sensors_section(tmp_path: Path) -> None:
    r = tune(trials=6, scenario="paper", refine=False, verify=False,
             storage=f"sqlite:///{tmp_path / 's.db'}")
    from halfcar_tune.study.views.report_data import collect_report_data

    assert collect_report_data(r.study, duration=2.0).sensors is None
