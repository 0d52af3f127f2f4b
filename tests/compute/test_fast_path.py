"""The inner loop's fast path against the reference path.

Fast: :func:`~halfcar_tune.compute.design.design` solves the Riccati equation from one
eigen-decomposition of the Hamiltonian and hands the closed loop's eigenvectors and their
inverse to the modal covariance. Reference: :func:`scipy.linalg.solve_continuous_are` for the
gain and :func:`scipy.linalg.solve_continuous_lyapunov` (balanced Bartels-Stewart, the
``bartels-stewart`` method of :func:`covariance_x90`) for the covariance, on the same weighted
problem.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from halfcar_tune.compute import design as design_module
from halfcar_tune.compute.evaluate import covariance_x90, evaluate_design, make_design
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from tests.conftest import random_weights

K_RTOL = 1e-7
"""Relative Frobenius distance of the fast gain from scipy's (the issue's figure; measured at
most 1.8e-9 over 1200 designs in the search box and at its corners)."""
X90_RTOL = 5e-5
"""Fast x90 against the Bartels-Stewart covariance of scipy's gain: the tolerance of
test_modal_covariance_equals_bartels_stewart (the balanced Bartels-Stewart solve loses about
2e-5 on the rear tyre deflection; measured here at most 1e-5)."""
EIGEN_BACKWARD = 1e-10
"""``||(A - B K) V - V Lambda||_F / ||A - B K||_F`` of the eigenpairs the fast path returns."""


def _weight_sets(seed: int) -> list[dict[str, float]]:
    """Four log-uniform points of the search box [1e-3, 1e3]^10 and two of its corners."""
    rng = np.random.default_rng(seed)
    points = [random_weights(rng) for _ in range(4)]
    corners = [dict(zip(TABLE3_VARIABLES, 10.0 ** (6 * rng.integers(0, 2, 10) - 3),
                        strict=True)) for _ in range(2)]
    return points + corners


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize("method", ["adm", "cm"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_path_equals_reference_path(plant, seed: int, method: str) -> None:
    for w in _weight_sets(seed):
        d = make_design(plant, method, Weights(**w))
        assert d.eigvecs_inv is not None  # the fast path was taken, not a fallback
        prob = d.problem
        assert prob is not None and d.P is not None
        P_ref = sla.solve_continuous_are(prob.A, prob.B, prob.Q, prob.R, s=prob.N)
        K_ref = np.linalg.solve(prob.R, prob.B.T @ P_ref + prob.N.T)
        assert _rel(d.K, K_ref) < K_RTOL
        assert _rel(d.P, P_ref) < K_RTOL
        # the eigenpairs belong to the returned gain's closed loop, and the inverse is one
        Acl = prob.A - prob.B @ d.K
        V, lam = d.eigvecs, d.eigvals
        assert np.linalg.norm(Acl @ V - V * lam) < EIGEN_BACKWARD * np.linalg.norm(Acl)
        np.testing.assert_allclose(np.linalg.norm(V, axis=0), 1.0, rtol=1e-12)
        np.testing.assert_allclose(d.eigvecs_inv @ V, np.eye(12), atol=1e-9)
        assert np.max(np.linalg.eigvals(Acl).real) == pytest.approx(d.spectral_abscissa,
                                                                     rel=1e-8)
        fast = np.array(list(evaluate_design(plant, d).x90.values()))
        ref = covariance_x90(plant.aug, K_ref, method="bartels-stewart")
        np.testing.assert_allclose(fast, ref, rtol=X90_RTOL, atol=1e-12 * ref.max())


def test_fast_and_general_solvers_agree(plant) -> None:
    """``fast=False`` (scipy's solver, eigenpairs by numpy) and the fast path: the same gain
    to 1e-8 and the same x90 to 1e-8 (the same modal covariance, other eigenvectors)."""
    rng = np.random.default_rng(3)
    for w in [Weights(), *(Weights(**random_weights(rng)) for _ in range(4))]:
        fast = make_design(plant, "adm", w)
        slow = make_design(plant, "adm", w, fast=False)
        assert slow.eigvecs_inv is None
        assert _rel(fast.K, slow.K) < 1e-8
        a = np.array(list(evaluate_design(plant, fast).x90.values()))
        b = np.array(list(evaluate_design(plant, slow).x90.values()))
        np.testing.assert_allclose(a, b, rtol=1e-8)


def test_failed_check_falls_back_to_the_schur_solver(plant, monkeypatch) -> None:
    """A fast solution failing its residual check is replaced by the ordered-Schur solver's
    (and its eigenpairs by numpy's), to the same numbers."""
    w = Weights(**random_weights(np.random.default_rng(4)))
    fast = make_design(plant, "adm", w)
    monkeypatch.setattr(design_module, "_RESIDUAL_TOL", 0.0)
    fallback = make_design(plant, "adm", w)
    assert fast.eigvecs_inv is not None and fallback.eigvecs_inv is None
    assert _rel(fallback.K, fast.K) < 1e-8
    a = np.array(list(evaluate_design(plant, fast).x90.values()))
    b = np.array(list(evaluate_design(plant, fallback).x90.values()))
    np.testing.assert_allclose(a, b, rtol=1e-8)


def test_batched_designs_and_evaluations_equal_single_ones(plant) -> None:
    """``measure_many`` (design_many + evaluate_many, the finite-difference points of one
    gradient together) against ``measure`` one by one: x90 to 1e-8 (measured 1.4e-10), and
    a weight set with no design (a zero force weight) is None in its place, not an error."""
    from halfcar_tune.errors import HalfcarError
    from halfcar_tune.study.problem.objectives import measure, measure_many

    rng = np.random.default_rng(6)
    for method in ("adm", "cm"):
        x0 = rng.uniform(-3, 3, 10)
        points = [x0] + [x0 + 1e-4 * e for e in np.eye(10)]
        ws = [Weights(**dict(zip(TABLE3_VARIABLES, (10.0 ** x).tolist(), strict=True)))
              for x in points]
        ws.insert(3, Weights(f1=0.0))
        many = measure_many(plant, method, ws)
        assert many[3] is None
        with pytest.raises(HalfcarError):
            measure(plant, method, ws[3])
        for w, m in zip(ws[:3] + ws[4:], many[:3] + many[4:], strict=True):
            one = measure(plant, method, w)
            assert m is not None
            for k, v in one.x90.items():
                assert m.x90[k] == pytest.approx(v, rel=1e-8, abs=1e-300), k
            assert m.spectral_abscissa == pytest.approx(one.spectral_abscissa, rel=1e-9)
