"""The matched weighting of a gain (Q = K'RK, N = K'R gives K back as its LQR gain), against
scipy's Riccati solver, and the checks of a gain record."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from halfcar_tune.compute.evaluate import make_design
from halfcar_tune.compute.weighting import (
    GainSpec,
    MatrixWeights,
    gain_design,
    matched_weights,
    weights_design,
)
from halfcar_tune.errors import DesignError
from halfcar_tune.model.scenario import Weights


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matched_weighting_gives_back_its_gain(plant, seed: int) -> None:
    """A stabilising gain (an ADM design of random weights, perturbed by 20 %) is the LQR
    gain of its matched weighting, by scipy's solver (P = 0) and by the project's."""
    rng = np.random.default_rng(seed)
    w = Weights(**{n: float(10 ** rng.uniform(-1, 1)) for n in Weights().as_dict()})
    d = make_design(plant, "adm", w)
    car = plant.car
    K = d.K * (1 + 0.2 * rng.uniform(-1, 1, d.K.shape))
    if not np.linalg.eigvals(car.A - car.B @ K).real.max() < 0:
        pytest.skip("the perturbed gain is not stabilising")
    mw = matched_weights(K, d.problem.R)
    np.testing.assert_allclose(mw.Q - mw.N @ np.linalg.inv(mw.R) @ mw.N.T, 0,
                               atol=1e-9 * np.abs(mw.Q).max())
    P = sla.solve_continuous_are(car.A, car.B, mw.Q, mw.R, s=mw.N)
    K_scipy = np.linalg.solve(mw.R, car.B.T @ P + mw.N.T)
    np.testing.assert_allclose(K_scipy, K, rtol=1e-6, atol=1e-6 * np.abs(K).max())
    K_own = weights_design(car, mw).K
    np.testing.assert_allclose(K_own, K, rtol=1e-9, atol=1e-9 * np.abs(K).max())
    # and the design of the gain itself carries the same weighting as its problem
    g = gain_design(car, K, d.problem.R)
    np.testing.assert_array_equal(g.K, K)
    np.testing.assert_allclose(g.problem.N, mw.N)


def test_a_full_weighting_designs_as_its_bryson_problem(plant) -> None:
    """Bryson's Q, R, N of Table 5 as a full weighting: the same gain as the ADM design."""
    d = make_design(plant, "adm", plant.scenario.weights)
    p = d.problem
    K = weights_design(plant.car, MatrixWeights(p.Q, p.R, p.N)).K
    np.testing.assert_allclose(K, d.K, rtol=1e-8, atol=1e-8 * np.abs(d.K).max())


def test_gain_design_refuses_an_unstable_gain_and_a_wrong_shape(plant) -> None:
    R = np.eye(2)
    K = np.zeros((2, 12))
    K[:, 0] = -1e6  # a negative spring of 1000 kN/m on the body's height at both axles
    with pytest.raises(DesignError, match="does not stabilise"):
        gain_design(plant.car, K, R)
    with pytest.raises(DesignError, match="shape"):
        gain_design(plant.car, np.zeros((2, 11)), R)


@pytest.mark.parametrize("record, match", [
    ({"K": [[1.0] * 12] * 2}, "needs K and R"),
    ({"K": [[1.0] * 11] * 2, "R": [[1, 0], [0, 1]]}, "must be 2 x 12"),
    ({"K": [[1.0] * 12] * 2, "R": [[1, 0], [0, -1]]}, "positive definite"),
    ({"K": [[float("nan")] * 12] * 2, "R": [[1, 0], [0, 1]]}, "not finite"),
    ({"K": "text", "R": [[1, 0], [0, 1]]}, "tables of numbers"),
    ([1, 2], "needs K and R"),
])
def test_a_gain_record_is_checked(record, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        GainSpec.from_record(record)


def test_a_gain_record_round_trips() -> None:
    rng = np.random.default_rng(5)
    spec = GainSpec(rng.normal(size=(2, 12)), np.diag(rng.uniform(1, 2, 2)))
    back = GainSpec.from_record(spec.to_record())
    np.testing.assert_array_equal(back.K, spec.K)
    np.testing.assert_array_equal(back.R, spec.R)
