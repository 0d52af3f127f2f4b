"""x90 evaluation: covariance methods, frequency-domain cross-check, calibration, API."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

import halfcar_tune
from halfcar_tune.compute.augmented import VARIABLES, build_augmented
from halfcar_tune.compute.evaluate import (
    LAMBDA90,
    covariance_x90,
    evaluate_design,
    frequency_domain_x90,
    make_design,
    prepare,
)
from halfcar_tune.errors import ParameterError, ScenarioError
from halfcar_tune.model.scenario import Weights

from .conftest import random_weights


def test_lambda90() -> None:
    from scipy.special import erfinv

    assert LAMBDA90 == pytest.approx(np.sqrt(2) * erfinv(0.9), rel=1e-14)
    assert LAMBDA90 == pytest.approx(1.6449, abs=1e-4)


@pytest.mark.parametrize("method", ["passive", "cm", "adm"])
def test_frequency_domain_agrees_with_covariance(plant, method: str) -> None:
    """Exact delay, quadrature of |H|^2 G against the Pade-10 Lyapunov solution: 1e-3."""
    d = make_design(plant, method)
    cov = covariance_x90(plant.aug, d.K)
    fd = frequency_domain_x90(plant.car, plant.scenario.road, d.K)
    nonzero = fd > 0
    assert_allclose(cov[nonzero], fd[nonzero], rtol=1e-3)
    assert np.all(cov[~nonzero] == 0)  # passive forces


@pytest.mark.parametrize("seed", [7, 8])
def test_frequency_domain_agrees_for_random_weights(plant, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(3):
        d = make_design(plant, "adm", Weights(**random_weights(rng)))
        cov = covariance_x90(plant.aug, d.K)
        fd = frequency_domain_x90(plant.car, plant.scenario.road, d.K, points=30_000)
        assert_allclose(cov, fd, rtol=1e-3)


def test_pade_order_4_is_not_enough_for_1e3(plant) -> None:
    """Why the default is order 10: order 4 misses the front tyre deflection of the Table 5
    ADM design by ~2e-3, and order 6 the forces of some designs in the search box by ~4e-3."""
    d = make_design(plant, "adm")
    fd = frequency_domain_x90(plant.car, plant.scenario.road, d.K)

    def err(order: int) -> float:
        aug = build_augmented(plant.car, plant.scenario.road, pade_order=order)
        return float(np.abs(covariance_x90(aug, d.K) / fd - 1).max())

    assert err(10) < 1e-4 < 1e-3 < err(4)


def test_modal_covariance_equals_bartels_stewart(plant) -> None:
    """Two Lyapunov solvers. The balanced Bartels-Stewart solve is the less accurate of the
    two (it loses ~2e-5 on the rear tyre deflection, where the modal solution agrees with
    the frequency-domain integral to 1e-7), hence the 5e-5 tolerance."""
    rng = np.random.default_rng(1)
    designs = [make_design(plant, m) for m in ("passive", "cm", "adm")]
    designs += [make_design(plant, "adm", Weights(**random_weights(rng))) for _ in range(10)]
    for d in designs:
        a = covariance_x90(plant.aug, d.K, eig=(d.eigvals, d.eigvecs))
        b = covariance_x90(plant.aug, d.K, method="bartels-stewart")
        assert_allclose(a, b, rtol=5e-5, atol=1e-12 * b.max())


def test_calibration_recomputed() -> None:
    """Scenario 'paper': Gd(n0) scaled so the passive body bounce x90 is Table 4's 7.7418 mm."""
    base = prepare("paper-table2")
    passive = evaluate_design(base, make_design(base, "passive")).x90["x"]
    # x90 scales with sqrt(Gd(n0)): recompute the scale by hand
    expected = 256e-6 * (7.7418e-3 / passive) ** 2
    cal = prepare("paper")
    assert cal.scenario.road.gd_n0 == pytest.approx(expected, rel=1e-10)
    assert cal.scenario.road.gd_n0 == pytest.approx(1.66e-5, rel=0.01)
    assert halfcar_tune.evaluate(method="passive")["x"] == pytest.approx(7.7418e-3, rel=1e-8)


def test_paper_table2_scenario_road() -> None:
    s = prepare("paper-table2").scenario
    assert s.road.std == pytest.approx(0.012, rel=2e-3)
    assert s.road.speed == 20.0


def test_x90_scales_with_road_roughness() -> None:
    """Linearity: every x90 is proportional to sqrt(Gd(n0))."""
    a = halfcar_tune.evaluate(scenario="paper-table2")
    b = halfcar_tune.evaluate(scenario="paper")
    ratio = np.sqrt(prepare("paper").scenario.road.gd_n0 / 256e-6)
    for k in VARIABLES:
        assert b[k] == pytest.approx(a[k] * ratio, rel=1e-7)


def test_evaluate_api() -> None:
    r = halfcar_tune.evaluate()
    assert list(r) == list(VARIABLES)
    assert all(isinstance(v, float) and v > 0 for v in r.values())
    # missing keys take Table 5; a given key changes the design
    same = halfcar_tune.evaluate(weights={"x": 1.0})
    assert same == r
    heavier = halfcar_tune.evaluate(weights={"xp1_acc": 100.0})
    assert heavier["xp1_acc"] < r["xp1_acc"]
    with pytest.raises(ParameterError, match=r"unknown key weights\.xx"):
        halfcar_tune.evaluate(weights={"xx": 1.0})
    with pytest.raises(ScenarioError, match="unknown scenario"):
        halfcar_tune.evaluate(scenario="nope")


def test_passive_has_no_force_and_adm_lowers_accelerations(plant) -> None:
    """Passive forces are zero; the design penalising accelerations lowers them."""
    passive = evaluate_design(plant, make_design(plant, "passive")).x90
    adm = evaluate_design(plant, make_design(plant, "adm")).x90
    assert passive["f1"] == 0 and passive["f2"] == 0
    assert adm["xp1_acc"] < passive["xp1_acc"] and adm["xp2_acc"] < passive["xp2_acc"]


def test_adm_acceleration_ratios_near_the_paper() -> None:
    """With the 0.2 m/s^2 reading, ADM/CM of the passenger accelerations are within 10 % of
    the paper's 0.301 and 0.453 (Table 4); with 0.2 % g they are far off."""
    from halfcar_tune.study.baseline import acceleration_ratios

    df = acceleration_ratios(prepare("paper").scenario).set_index("preset")
    assert df.loc["paper", "xp1_acc adm/cm"] == pytest.approx(0.301, rel=0.1)
    assert df.loc["paper", "xp2_acc adm/cm"] == pytest.approx(0.453, rel=0.1)
    assert df.loc["paper-literal", "xp1_acc adm/cm"] < 0.5 * 0.301
