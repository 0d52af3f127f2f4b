"""The output-feedback bound: its inner LQG optimum by two formulas and by the full loop,
its weak duality against real designs, its order with the information, its limit case."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.lqg import controller_of_gain, lqg_design
from halfcar_tune.compute.lqg_statistics import evaluate_lqg
from halfcar_tune.compute.of_bound import (
    ACCELERATIONS,
    CONSTRAINED,
    dual_value,
    output_feedback_bound,
)
from halfcar_tune.compute.sampled import sample_plant
from halfcar_tune.model.scenario import TABLE3_VARIABLES
from halfcar_tune.model.sensors import SensorSet
from halfcar_tune.study.problem.objectives import lqg_problem, sampled_plant

LAMBDA90 = 1.6448536269514722


@pytest.fixture(scope="module")
def plant():
    return prepare("paper-sensors")


@pytest.fixture(scope="module")
def sp(plant):
    return sampled_plant(plant)


@pytest.fixture(scope="module")
def bounds(plant, sp):
    lim = plant.scenario.limits
    return {info: output_feedback_bound(sp, lim, information=info)
            for info in ("state", "sensors")}


def _random_weights(plant, rng: np.random.Generator) -> dict[str, float]:
    """Positive weights [1/unit^2] on every Table 3 variable, each of order 1/cap^2 times a
    log-uniform factor in [1e-3, 1]."""
    lim = plant.scenario.limits.as_dict()
    return {v: float(10 ** rng.uniform(-3, 0)) / (lim[v] / LAMBDA90) ** 2
            for v in TABLE3_VARIABLES}


def _variances(ev) -> np.ndarray:
    return np.array([(ev.x90[v] / LAMBDA90) ** 2 for v in TABLE3_VARIABLES])


@pytest.mark.parametrize("seed", [0, 1])
def test_inner_optimum_by_the_covariance_and_by_the_separation_formula(plant, sp, seed) -> None:
    """sum w var from the prediction's Lyapunov equation equals tr(S Qw) + tr(K'HK Sigma_d),
    to 1e-5 relative, for random weights."""
    rng = np.random.default_rng(seed)
    for _ in range(3):
        r = dual_value(sp, plant.scenario.limits, _random_weights(plant, rng))
        assert r.cost == pytest.approx(r.trace_cost, rel=1e-5)


@pytest.mark.parametrize("seed", [2, 3])
def test_inner_optimum_is_the_full_loop_of_its_controller(plant, sp, seed) -> None:
    """The variances the bound computes for its optimal controller (one Lyapunov equation of
    the prediction) equal those of the same controller built as a sampled LQG controller
    (Kalman filter, predictor, command buffer) and evaluated over the loop's truth and
    controller states: by blocks to 2e-6, by the whole loop's Lyapunov equation (squared
    doubling, whose small variances are good to a few 1e-5) to 1e-4."""
    rng = np.random.default_rng(seed)
    r = dual_value(sp, plant.scenario.limits, _random_weights(plant, rng))
    ctrl = controller_of_gain(sp, r.K)
    np.testing.assert_allclose(_variances(evaluate_lqg(sp, ctrl)), r.variance, rtol=2e-6)
    np.testing.assert_allclose(_variances(evaluate_lqg(sp, ctrl, method="full")), r.variance,
                               rtol=1e-4)


@pytest.mark.parametrize("seed", [4, 5])
def test_no_lqg_design_beats_the_inner_optimum(plant, sp, seed) -> None:
    """For random output weights, every LQG design of random search weights costs at least
    the inner optimum (it is one of the controllers the optimum is taken over)."""
    rng = np.random.default_rng(seed)
    out = _random_weights(plant, rng)
    w = np.array([out[v] for v in TABLE3_VARIABLES])
    best = dual_value(sp, plant.scenario.limits, out).cost
    base = plant.scenario.weights
    for _ in range(4):
        weights = dataclasses.replace(base, **{
            f.name: getattr(base, f.name) * float(10 ** rng.uniform(-2, 2))
            for f in dataclasses.fields(base)})
        ev = evaluate_lqg(sp, lqg_design(sp, lqg_problem(plant, "adm", weights)))
        assert float(w @ _variances(ev)) >= best * (1 - 1e-9)


def test_bound_brackets_and_information_order(plant, bounds) -> None:
    """state information <= sensors; each bound <= its own controller's comfort, which meets
    the caps; the Table 5 LQG design is no better than the bound."""
    st, se = bounds["state"], bounds["sensors"]
    assert st.comfort <= se.comfort
    for b in (st, se):
        assert b.achieved_feasible
        # its controller may sit up to CAP_TOLERANCE (1e-4) above an active cap, and so a
        # hair below the bound: 4e-7 on paper-sensors
        assert b.comfort <= b.achieved_comfort * (1 + 1e-5)
        assert b.gap < 2e-3
        assert all(b.multipliers[f"lambda_{v}"] >= 0 for v in CONSTRAINED)
    sp = sampled_plant(plant)
    ev = evaluate_lqg(sp, lqg_design(sp, lqg_problem(plant, "adm", plant.scenario.weights)))
    lim = plant.scenario.limits.as_dict()
    table5 = max(ev.x90[v] / lim[v] for v in ACCELERATIONS)
    assert se.comfort < table5


def _scaled_noise(plant, k: float):
    s = plant.scenario.sensors
    scaled = SensorSet(tuple((n, d * k) for n, d in s.noise), s.sample_rate, s.delay_samples)
    return sample_plant(plant, scaled, wk=False)


def test_noisier_sensors_never_lower_the_bound(plant, bounds) -> None:
    """Less information, a higher bound: noise x 10 >= nominal >= noise / 10 >= state."""
    lim = plant.scenario.limits
    loud = output_feedback_bound(_scaled_noise(plant, 10.0), lim).comfort
    quiet = output_feedback_bound(_scaled_noise(plant, 0.1), lim).comfort
    nominal = bounds["sensors"].comfort
    assert loud >= nominal * (1 - 1e-6)
    assert nominal >= quiet * (1 - 1e-6)
    assert quiet >= bounds["state"].comfort * (1 - 1e-6)
    assert loud > nominal * 1.001  # the noise matters at this level


@pytest.mark.slow
def test_state_information_at_high_rate_converges_to_the_lmi_bound(plant) -> None:
    """With the whole state read exactly, no delay and the rate going up, the sampled bound
    tends to the continuous LMI bound (cvxpy): within 2e-3 at 500 Hz, 2e-4 at 5 kHz (the
    LMI's own tolerance is 1e-4)."""
    from halfcar_tune.compute.lmi import comfort_bound

    lmi = comfort_bound(plant).comfort
    s = plant.scenario.sensors
    gaps = []
    for fs in (500.0, 5000.0):
        sp = sample_plant(plant, s, sample_rate=fs, delay_samples=0, wk=False)
        b = output_feedback_bound(sp, plant.scenario.limits, information="state")
        gaps.append(abs(b.comfort / lmi - 1))
    assert gaps[0] < 2e-3
    assert gaps[1] < 2e-4
    assert math.isfinite(lmi)


def test_a_gain_of_neither_shape_is_refused(sp) -> None:
    from halfcar_tune.errors import ParameterError

    with pytest.raises(ParameterError, match=r"shape \(2, 5\)"):
        controller_of_gain(sp, np.zeros((2, 5)))


def test_more_caps_never_lower_the_bound(plant, sp, bounds) -> None:
    """Caps on the travels and tighter force caps: a smaller feasible set, a bound at least
    as high; the controller at the multipliers meets the added caps."""
    lim = plant.scenario.limits
    caps = {"travel1": 0.04, "travel2": 0.04, "f1": 320.0, "f2": 320.0}
    b = output_feedback_bound(sp, lim, caps=caps)
    assert b.comfort >= bounds["sensors"].comfort * (1 - 1e-6)
    assert b.achieved_feasible
    for name, cap in caps.items():
        assert b.x90[name] <= cap * (1 + 1e-4)
    assert set(b.multipliers) >= {"lambda_travel1", "lambda_f1"}


def test_a_cap_on_an_unknown_response_is_refused(plant, sp) -> None:
    from halfcar_tune.errors import ParameterError

    with pytest.raises(ParameterError, match="no cap can be set on 'xp1_acc'"):
        output_feedback_bound(sp, plant.scenario.limits, caps={"xp1_acc": 1.0})
    with pytest.raises(ParameterError, match="the cap of travel1 must be positive"):
        output_feedback_bound(sp, plant.scenario.limits, caps={"travel1": -1.0})


def test_the_two_formulas_agree_with_an_actuator_lag() -> None:
    """With a 15 Hz lag the Riccati equation is cheap-control ill-conditioned (the solvers'
    solution was indefinite, and the separation formula read -32 against a cost of 0.11); the
    policy iteration makes the gain's value consistent: the formulas agree to 1e-5."""
    from halfcar_tune.model.hardware import Actuator
    from halfcar_tune.model.scenario import load_scenario

    s = load_scenario("paper-sensors")
    plant = prepare(dataclasses.replace(s, actuator=Actuator(max_force=500.0, bandwidth=15.0)))
    sp = sampled_plant(plant)
    rng = np.random.default_rng(7)
    for _ in range(3):
        r = dual_value(sp, plant.scenario.limits, _random_weights(plant, rng))
        assert r.cost == pytest.approx(r.trace_cost, rel=1e-5)
