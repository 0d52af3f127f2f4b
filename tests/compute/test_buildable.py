"""The gain's buildability measures: closed forms, a second method, exact derivatives."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from halfcar_tune.compute.buildable import gain_measures, gain_measures_jacobian
from halfcar_tune.compute.evaluate import make_design, prepare
from halfcar_tune.model.scenario import Weights


@pytest.fixture(scope="module")
def plant():
    return prepare("paper")


def test_passive_car_rises_with_the_road_and_holds_no_force(plant) -> None:
    """K = 0: after a step h under both wheels every height rises by h, the pitch stays 0
    and no force is needed; the damping ratios are the passive modes'."""
    car = plant.car
    K = np.zeros((2, 12))
    lam = np.linalg.eigvals(car.A)
    g = gain_measures(car, K, lam, step_height=0.05)
    assert np.allclose(g.step_force, 0.0, atol=1e-12)
    assert np.allclose(g.noise_force, 0.0, atol=1e-12)
    xs = -np.linalg.solve(car.A, car.G @ np.array([0.05, 0.05, 0.0, 0.0]))
    assert np.allclose(xs, [0.05, 0, 0.05, 0.05, 0.05, 0.05, 0, 0, 0, 0, 0, 0], atol=1e-12)
    assert g.min_damping == pytest.approx(float(np.min(-lam.real / np.abs(lam))), rel=1e-12)


def test_step_force_is_the_settled_simulation(plant) -> None:
    """Second method: the closed loop driven by the step from rest, integrated exactly
    (matrix exponential) for 60 s, holds the equilibrium force to 1e-6."""
    car = plant.car
    d = make_design(plant, "adm", Weights())
    g = gain_measures(car, d.K, d.eigvals, step_height=0.05)
    Acl = car.A - car.B @ d.K
    w = car.G @ np.array([0.05, 0.05, 0.0, 0.0])
    n = Acl.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = Acl, w
    x = sla.expm(M * 60.0)[:n, n]  # x(60 s) from x(0) = 0 under the constant step input
    assert -d.K @ x == pytest.approx(g.step_force, rel=1e-6)
    assert g.step_force[0] == pytest.approx(-512.81, abs=0.01)  # Table 5 ADM: above 450 N
    assert g.noise_force[0] == pytest.approx(72.26, abs=0.01)  # the 72 N


@pytest.mark.parametrize("seed", [0, 1])
def test_jacobian_against_central_differences(plant, seed: int) -> None:
    car = plant.car
    d = make_design(plant, "adm", Weights())
    rng = np.random.default_rng(seed)
    dK = rng.standard_normal((3, 2, 12)) * np.abs(d.K)[None]
    J = gain_measures_jacobian(car, d.K, d.eigvals, d.eigvecs, np.linalg.inv(d.eigvecs), dK,
                               step_height=0.05)
    h = 1e-6
    for p in range(3):
        mp, mm = (gain_measures(car, K, np.linalg.eigvals(car.A - car.B @ K), step_height=0.05)
                  for K in (d.K + h * dK[p], d.K - h * dK[p]))
        assert (mp.step_force - mm.step_force) / (2 * h) == pytest.approx(J.step_force[:, p],
                                                                        rel=1e-6)
        assert (mp.noise_force - mm.noise_force) / (2 * h) == pytest.approx(J.noise_force[:, p],
                                                                          rel=1e-6)
        assert (mp.min_damping - mm.min_damping) / (2 * h) == pytest.approx(
            J.damping[int(np.argmin(gain_measures(car, d.K, d.eigvals).damping)), p],
            rel=1e-5)
