"""LQR designs: Bryson's rule, ADM's output weighting, the fast Riccati solver."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from numpy.testing import assert_allclose

from halfcar_tune.compute.design import bryson, design, lqr_problem
from halfcar_tune.compute.riccati import LqrProblem, lqr
from halfcar_tune.errors import DesignError
from halfcar_tune.model.scenario import Limits, Weights
from halfcar_tune.model.vehicle import VehicleParams, build_half_car
from tests.conftest import random_weights

CAR = build_half_car()
LIMITS = Limits()


def test_bryson_rule() -> None:
    Q, R, S = bryson(Weights(), LIMITS)
    assert_allclose(np.diag(Q)[:6], [1 / 0.01**2, 1 / 0.05**2, 1 / 0.01**2, 6 / 0.01**2,
                                     1 / 0.05**2, 3 / 0.05**2])
    assert_allclose(np.diag(Q)[6:], 0)
    assert_allclose(np.diag(R), [1 / 500**2, 8 / 500**2])
    assert_allclose(np.diag(S), [1 / 0.2**2, 2 / 0.2**2])


def test_adm_reduces_to_eq19() -> None:
    """Qn = Q + v1' S1 v1 + v2' S2 v2 with v1, v2 from docs/paper-notes.md §3 (not the
    printed v2)."""
    p = CAR.params
    Q, R, S = bryson(Weights(), LIMITS)
    v1 = np.array([p.k_p1, p.k_p1 * p.d1, -p.k_p1, 0, 0, 0,
                   p.c_p1, p.c_p1 * p.d1, -p.c_p1, 0, 0, 0]) / p.m_p1
    v2 = np.array([p.k_p2, -p.k_p2 * p.d2, 0, -p.k_p2, 0, 0,
                   p.c_p2, -p.c_p2 * p.d2, 0, -p.c_p2, 0, 0]) / p.m_p2
    prob = lqr_problem(CAR, Q, R, S)
    Qn = Q + S[0, 0] * np.outer(v1, v1) + S[1, 1] * np.outer(v2, v2)
    assert_allclose(prob.Q, Qn, rtol=1e-12)
    assert_allclose(prob.N, 0)  # Dz = 0: the seats carry no actuator
    assert_allclose(prob.R, R)


def test_scalar_integrator_closed_form() -> None:
    """x' = u, cost q x^2 + r u^2: P = sqrt(q r), K = sqrt(q / r) (python-control's check)."""
    for q, r in [(1.0, 1.0), (4.0, 0.25), (1e-3, 1e3)]:
        prob = LqrProblem(np.zeros((1, 1)), np.ones((1, 1)), np.array([[q]]), np.array([[r]]),
                          np.zeros((1, 1)))
        K, P, eig, _ = lqr(prob)
        assert_allclose(P, [[np.sqrt(q * r)]], rtol=1e-12)
        assert_allclose(K, [[np.sqrt(q / r)]], rtol=1e-12)
        assert_allclose(eig, [-np.sqrt(q / r)], rtol=1e-12)


def _designs() -> list[tuple[str, dict[str, float]]]:
    rng = np.random.default_rng(20261212)
    cases = [("cm", Weights().as_dict()), ("adm", Weights().as_dict())]
    cases += [("adm", random_weights(rng)) for _ in range(8)]
    cases += [("cm", random_weights(rng)) for _ in range(4)]
    return cases


@pytest.mark.parametrize(("method", "w"), _designs())
def test_fast_riccati_agrees_with_scipy(method: str, w: dict[str, float]) -> None:
    fast = design(CAR, method=method, weights=Weights(**w), limits=LIMITS)
    slow = design(CAR, method=method, weights=Weights(**w), limits=LIMITS, fast=False)
    ref = sla.solve_continuous_are(fast.problem.A, fast.problem.B, fast.problem.Q,
                                   fast.problem.R, s=fast.problem.N)
    K_ref = np.linalg.solve(fast.problem.R, fast.problem.B.T @ ref + fast.problem.N.T)
    assert np.linalg.norm(fast.K - K_ref) / np.linalg.norm(K_ref) < 1e-7
    assert np.linalg.norm(slow.K - K_ref) / np.linalg.norm(K_ref) < 1e-12
    assert fast.spectral_abscissa < 0


def test_cross_term_matches_python_control() -> None:
    """The general output-weighted form (lqry): z = Cz x + Dz u with Dz != 0."""
    import control

    rng = np.random.default_rng(5)
    Q, R, _ = bryson(Weights(), LIMITS)
    Cz = CAR.passenger_acceleration_rows
    Dz = rng.normal(size=(2, 2)) * 1e-3
    S = np.diag([25.0, 50.0])
    Qn = Q + Cz.T @ S @ Cz
    Rn = R + Dz.T @ S @ Dz
    prob = LqrProblem(CAR.A, CAR.B, (Qn + Qn.T) / 2, (Rn + Rn.T) / 2, Cz.T @ S @ Dz)
    K, _, _, _ = lqr(prob)
    K_ref, _, _ = control.lqr(CAR.A, CAR.B, prob.Q, prob.R, prob.N)
    assert_allclose(K, K_ref, rtol=1e-7, atol=1e-9 * np.abs(K_ref).max())


def test_zero_force_weight_is_a_design_error() -> None:
    with pytest.raises(DesignError, match="R must be positive definite"):
        design(CAR, method="adm", weights=Weights(f1=0.0), limits=LIMITS)


def test_unstabilisable_plant_is_a_design_error() -> None:
    # an undamped oscillator that no input reaches
    A = np.array([[0.0, 1.0], [-1.0, 0.0]])
    B = np.zeros((2, 1))
    prob = LqrProblem(A, B, np.eye(2), np.eye(1), np.zeros((2, 1)))
    with pytest.raises(DesignError, match="not stabilisable"):
        lqr(prob)


def test_unknown_method() -> None:
    with pytest.raises(DesignError, match="unknown method"):
        design(CAR, method="lqg", weights=Weights(), limits=LIMITS)


def test_undamped_car_is_still_stabilised() -> None:
    car = build_half_car(VehicleParams(c1=0, c2=0, c_p1=0, c_p2=0, c_t1=0, c_t2=0))
    d = design(car, method="adm", weights=Weights(), limits=LIMITS)
    assert d.spectral_abscissa < 0
