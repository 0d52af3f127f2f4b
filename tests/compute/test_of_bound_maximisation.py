"""The output-feedback bound's maximisation reaches the dual optimum beyond the one case the
other tests cover (one sample of delay, an ideal actuator): without delay, and with the
scenario's actuator lag (review findings; these fail on 3e98fd2).

Each value the code reports is a valid bound (weak duality), but the maximisation stops
early: one inner Riccati solve fails in the line search (``_solve`` raises, ``negative``
returns ``1e30`` with a zero gradient) and L-BFGS-B ends there. A restart from the final
multipliers reaches 0.1466 (sensors) and 0.1135 (state) at ``delay_samples = 0`` where the
code reports 0.1421 and 0.1073, and at least 0.1536 with a 15 Hz lag where it reports 0.0671
(and raises for the state information)."""

from __future__ import annotations

import dataclasses

import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.of_bound import output_feedback_bound
from halfcar_tune.compute.sampled import sample_plant
from halfcar_tune.model.hardware import Actuator
from halfcar_tune.model.scenario import load_scenario
from halfcar_tune.study.problem.objectives import sampled_plant
from halfcar_tune.study.yardsticks.sensor_bounds import bound_caps


@pytest.mark.parametrize("information", ["state", "sensors"])
def test_bound_without_delay_reaches_the_optimum_under_the_buildability_caps(information) -> None:
    plant = prepare("paper-sensors")
    sensors = plant.scenario.sensors
    assert sensors is not None
    sp = sample_plant(plant, sensors, delay_samples=0, wk=False)
    b = output_feedback_bound(sp, plant.scenario.limits, information=information,
                              caps=bound_caps(plant))
    assert b.achieved_feasible, b.status
    assert b.gap < 2e-3


@pytest.mark.parametrize("information", ["state", "sensors"])
def test_bound_with_an_actuator_lag_is_computed_and_reaches_the_optimum(information) -> None:
    s = load_scenario("paper-sensors")
    plant = prepare(dataclasses.replace(s, actuator=Actuator(max_force=500.0, bandwidth=15.0)))
    sp = sampled_plant(plant)
    assert sp.actuator_bandwidth == 15.0
    b = output_feedback_bound(sp, plant.scenario.limits, information=information,
                              caps=bound_caps(plant))  # state: SolverError on 3e98fd2
    assert b.achieved_feasible, b.status
    assert b.gap < 2e-2  # sensors: 1.7 on 3e98fd2 (bound 0.0671, its controller 0.1818)
