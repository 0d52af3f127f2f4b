"""A design's loop on cars within their tolerances (issue 28 item 3): each draw's exact x90
is checked against identities that do not go through the draw's plant."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import covariance_x90, make_design, prepare
from halfcar_tune.compute.lqg_statistics import evaluate_lqg
from halfcar_tune.compute.tolerance import (
    TOLERANCES,
    ModelDraw,
    check_tolerances,
    draw_plant,
    gain_draws,
    model_draws,
)
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.scenario import TABLE3_VARIABLES
from halfcar_tune.study.problem.objectives import lqg_controller, sampled_plant

BODY = [v for v in TABLE3_VARIABLES if v not in ("f1", "f2")]


@pytest.fixture(scope="module")
def paper():
    plant = prepare("paper")
    return plant, make_design(plant, "adm").K


@pytest.fixture(scope="module")
def sensors():
    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    return plant, sp, lqg_controller(plant, "adm", plant.scenario.weights, sp)


def test_the_nominal_draw_is_the_nominal_evaluation(paper) -> None:
    plant, K = paper
    c = check_tolerances(plant, [ModelDraw("nominal")], K=K)
    ref = covariance_x90(plant.aug, K)
    for v in TABLE3_VARIABLES:
        assert c.results[0].x90[v] == pytest.approx(ref[VARIABLES.index(v)], rel=1e-10)


@pytest.mark.parametrize("gains", [(0.7, 0.7), (1.4, 1.0), (1.0, 0.7)])
def test_an_actuator_gain_is_the_nominal_car_under_the_scaled_gain(paper, gains) -> None:
    """Actuators that deliver G times the command: the loop ``A - B G K`` is the nominal
    car's under the gain ``G K`` (the body's responses equal; the force rows stay the
    command)."""
    plant, K = paper
    r = check_tolerances(plant, [ModelDraw("g", gains)], K=K).results[0]
    ref = covariance_x90(plant.aug, np.diag(gains) @ K)
    for v in BODY:
        assert r.x90[v] == pytest.approx(ref[VARIABLES.index(v)], rel=1e-9)
    nominal = covariance_x90(plant.aug, K)
    assert r.x90["f1"] != pytest.approx(nominal[VARIABLES.index("f1")], rel=1e-3)


def test_a_speed_draw_is_the_scenario_at_that_speed(paper) -> None:
    """The draw's road at 25 m/s is the calibrated road at 25 m/s (its Gd(n0) kept: the same
    road surface driven faster), with its rear-wheel delay."""
    plant, K = paper
    r = check_tolerances(plant, [ModelDraw("fast", speed=25.0)], K=K).results[0]
    s = plant.scenario
    fast = prepare(dataclasses.replace(s, road=dataclasses.replace(s.road, speed=25.0),
                                       calibration=None))
    ref = covariance_x90(fast.aug, K)
    for v in TABLE3_VARIABLES:
        assert r.x90[v] == pytest.approx(ref[VARIABLES.index(v)], rel=1e-10)
    assert r.x90["xp1_acc"] > 1.05 * check_tolerances(
        plant, [ModelDraw("n")], K=K).results[0].x90["xp1_acc"]


def test_a_heavier_body_has_its_own_mass_and_inertia(paper) -> None:
    plant, _ = paper
    p = draw_plant(plant, ModelDraw("m", vehicle=(("m", 1.1), ("k2", 0.85))))
    v0, v = plant.scenario.vehicle, p.scenario.vehicle
    assert v.m == pytest.approx(1.1 * v0.m) and v.I_p == pytest.approx(1.1 * v0.I_p)
    assert v.k2 == pytest.approx(0.85 * v0.k2) and v.k1 == v0.k1
    # the passive car's body bounce frequency falls as sqrt(k / m)
    assert p.car.M[0, 0] == pytest.approx(1.1 * plant.car.M[0, 0])


def test_the_lqg_nominal_draw_is_the_loop_the_search_evaluates(sensors) -> None:
    plant, sp, ctrl = sensors
    r = check_tolerances(plant, [ModelDraw("nominal")], controller=(sp, ctrl)).results[0]
    ref = evaluate_lqg(sp, ctrl).x90
    for v in TABLE3_VARIABLES:
        assert r.x90[v] == pytest.approx(ref[v], rel=1e-8)


def test_lqg_sensor_scale_and_inverse_actuator_gain_cancel(sensors) -> None:
    """Every sensor reading c times the truth and actuators delivering 1/c times the
    command: the controller's state scaled by c is the nominal one, and the delivered force
    is the nominal command (the accelerometers see it), so the body's x90 are the nominal
    loop's; the command is c times the nominal."""
    plant, sp, ctrl = sensors
    c = 1.04
    n = ctrl.B.shape[1]
    draw = ModelDraw("c", (1 / c, 1 / c), (c,) * n)
    r = check_tolerances(plant, [draw], controller=(sp, ctrl)).results[0]
    ref = evaluate_lqg(sp, ctrl).x90
    # equal to the rounding of two covariance solves of differently scaled loops (4e-6
    # measured on xp1_acc; the LQG loop's covariance over [truth, estimate] cancels, up to
    # 6e-5 relative on equal problems: test_lqg_search)
    for v in BODY:
        assert r.x90[v] == pytest.approx(ref[v], rel=1e-4)
    assert r.x90["f1"] == pytest.approx(c * ref["f1"], rel=1e-4)
    # and a scale alone is not the nominal loop
    alone = check_tolerances(plant, [ModelDraw("s", (1.0, 1.0), (c,) * n)],
                             controller=(sp, ctrl)).results[0]
    assert abs(alone.x90["xp1_acc"] / ref["xp1_acc"] - 1) > 1e-3


def test_state_feedback_table5_survives_every_gain_corner(paper) -> None:
    plant, K = paper
    c = check_tolerances(plant, gain_draws(), K=K)
    assert len(c.results) == 6 and c.passed == 6
    assert all(r.decay > 0.1 for r in c.results)


def test_plain_lqg_fails_a_gain_corner_the_structured_one_survives(sensors) -> None:
    """The issue's finding: the plain LQG controller of Table 5 goes unstable at 1.4 x
    actuator gain; paper-sensors' [lqg] structure keeps it stable there."""
    plant, sp, ctrl = sensors
    from halfcar_tune.compute.lqg import lqg_design
    from halfcar_tune.study.problem.objectives import lqg_problem

    plain = lqg_design(sp, lqg_problem(plant, "adm", plant.scenario.weights))
    both = [ModelDraw("both x1.4", (1.4, 1.4))]
    assert not check_tolerances(plant, both, controller=(sp, plain)).results[0].stable
    assert check_tolerances(plant, both, controller=(sp, ctrl)).results[0].stable


def test_model_draws_are_seeded_and_within_the_ranges() -> None:
    a = model_draws(np.random.default_rng(3), 20, 7)
    b = model_draws(np.random.default_rng(3), 20, 7)
    assert a == b and len(a) == 20
    for d in a:
        assert all(TOLERANCES.actuator_gain[0] <= g <= TOLERANCES.actuator_gain[1]
                   for g in d.actuator_gain)
        assert len(d.sensor_scale) == 7
        assert all(0.95 <= s <= 1.05 for s in d.sensor_scale)
        assert d.speed is not None and 15.0 <= d.speed <= 25.0
    assert model_draws(np.random.default_rng(4), 20, 7) != a
    with pytest.raises(ParameterError, match="model draws"):
        model_draws(np.random.default_rng(0), 0)


def test_a_gain_and_a_controller_together_are_refused(paper, sensors) -> None:
    plant, K = paper
    _, sp, ctrl = sensors
    with pytest.raises(ParameterError, match="not both"):
        check_tolerances(plant, [ModelDraw("n")], K=K, controller=(sp, ctrl))


def test_a_speed_scheduled_controller_is_the_design_at_that_speed(sensors) -> None:
    """The schedule at the design speed gives back the nominal controller; at 15 m/s the
    scheduled controller (its filter's road model and rear-wheel delay that speed's) does
    better on that car than the nominal one, whose road model is wrong there."""
    from halfcar_tune.study.problem.objectives import speed_schedule

    plant, sp, ctrl = sensors
    sched = speed_schedule(plant, "adm", plant.scenario.weights)
    np.testing.assert_allclose(sched(plant.scenario.road.speed).A, ctrl.A, rtol=1e-9,
                               atol=1e-9 * np.abs(ctrl.A).max())
    slow = [ModelDraw("v15", speed=15.0)]
    fixed = check_tolerances(plant, slow, controller=(sp, ctrl)).results[0]
    scheduled = check_tolerances(plant, slow, controller=(sp, ctrl), schedule=sched)
    assert scheduled.scheduled and not check_tolerances(plant, slow,
                                                        controller=(sp, ctrl)).scheduled
    assert scheduled.results[0].ratio < fixed.ratio
