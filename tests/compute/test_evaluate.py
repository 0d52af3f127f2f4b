"""x90 evaluation: covariance methods, frequency-domain cross-check, calibration, API."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

import halfcar_tune
from halfcar_tune.compute.augmented import VARIABLES, build_augmented
from halfcar_tune.compute.evaluate import (
    LAMBDA90,
    covariance_x90,
    evaluate_design,
    make_design,
    prepare,
)
from halfcar_tune.compute.independent_x90 import exact_delay_x90, frequency_domain_x90
from halfcar_tune.errors import HalfcarError, ParameterError, ScenarioError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights, load_scenario
from tests.conftest import random_weights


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


EXTREME = {**dict.fromkeys(TABLE3_VARIABLES, 1e3), "f1": 1e-3, "f2": 1e-3}
"""Cheap forces, everything else dear: a wide-band actuator."""
WORST_CORNER = {**dict.fromkeys(TABLE3_VARIABLES, 1e3), "xp2": 1e-3, "xt1": 1e-3,
                "xp2_acc": 1e-3, "f2": 1e-3}
"""The corner of [1e-3, 1e3]^10 where the Pade-10 covariance is furthest from the exact delay
(f2 of the ADM design), found over all 1024 corners."""


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b) / b


@pytest.mark.parametrize("method", ["passive", "cm", "adm", "extreme"])
def test_exact_delay_reference_agrees_with_the_frequency_domain_integral(plant,
                                                                         method: str) -> None:
    """Two independent treatments of the true delay (matrix exponential, quadrature)."""
    d = (make_design(plant, "adm", Weights(**EXTREME)) if method == "extreme"
         else make_design(plant, method))
    ex = exact_delay_x90(plant.car, plant.scenario.road, d.K)
    fd = frequency_domain_x90(plant.car, plant.scenario.road, d.K)
    nonzero = fd > 0
    assert_allclose(ex[nonzero], fd[nonzero], rtol=5e-5)  # measured: at most 9e-6
    assert np.all(ex[~nonzero] == 0)


def test_pade10_covariance_against_the_exact_delay_over_the_search_box(plant) -> None:
    """The README's figure. Every response but the forces within 1e-3 of the exact delay
    (measured over all 1024 corners and 1000 random points: 3.3e-4); the forces within
    1.1e-2, worst at a corner with w_f2 = 1e-3 (1.05e-2) and 4.2e-3 at EXTREME."""
    rng = np.random.default_rng(2024)
    corners = [dict(zip(TABLE3_VARIABLES, 10.0 ** (6 * rng.integers(0, 2, 10) - 3),
                        strict=True)) for _ in range(40)]
    points = [random_weights(rng) for _ in range(40)]
    forces = [VARIABLES.index("f1"), VARIABLES.index("f2")]
    others = [i for i in range(len(VARIABLES)) if i not in forces]
    worst_force = worst_other = 0.0
    evaluated = 0
    for w in [*corners, *points, EXTREME, WORST_CORNER]:
        try:
            d = make_design(plant, "adm", Weights(**w))
            cov = covariance_x90(plant.aug, d.K, eig=(d.eigvals, d.eigvecs))
        except HalfcarError:  # no design for these weights: not a trial of any study
            continue
        r = _rel(cov, exact_delay_x90(plant.car, plant.scenario.road, d.K))
        worst_force = max(worst_force, float(r[forces].max()))
        worst_other = max(worst_other, float(r[others].max()))
        evaluated += 1
    assert evaluated >= 78
    assert worst_other < 1e-3
    assert worst_force < 1.1e-2

    def f2_error(w: dict[str, float]) -> float:
        d = make_design(plant, "adm", Weights(**w))
        cov = covariance_x90(plant.aug, d.K, eig=(d.eigvals, d.eigvecs))
        return float(_rel(cov, exact_delay_x90(plant.car, plant.scenario.road, d.K))[forces[1]])

    assert f2_error(WORST_CORNER) == pytest.approx(1.05e-2, rel=0.03)
    assert f2_error(EXTREME) == pytest.approx(4.15e-3, rel=0.03)


@pytest.mark.parametrize("method", ["passive", "adm"])
def test_stiff_tyre_covariance_against_the_exact_delay(method: str) -> None:
    """Tyres of 1e12 N/m: the covariance stays within 1e-3 of the exact delay (measured
    4.1e-4 passive, 1.5e-4 ADM); the frequency-domain integral does not (its grid stops at
    1e4 Hz, below the wheel hop at 13 to 17 kHz), hence the exact-delay reference."""
    from dataclasses import replace

    s = load_scenario("paper")
    p = prepare(replace(s, vehicle=replace(s.vehicle, k_t1=1e12, k_t2=1e12)))
    d = make_design(p, method)
    ex = exact_delay_x90(p.car, p.scenario.road, d.K)
    nonzero = ex > 0
    cov = covariance_x90(p.aug, d.K, eig=(d.eigvals, d.eigvecs))
    assert _rel(cov[nonzero], ex[nonzero]).max() < 1e-3
    fd = frequency_domain_x90(p.car, p.scenario.road, d.K)
    i = VARIABLES.index("tyre1")
    assert abs(fd[i] - ex[i]) / ex[i] > 0.5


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


def test_changed_scenario_file_is_reloaded(tmp_path: Path) -> None:
    """The loaded scenario is cached by the file's resolved path, modification time and size:
    a rewrite is seen whether it changes the size or only the time."""
    p = tmp_path / "s.toml"
    p.write_text("[road]\nspeed = 20.0\n")
    first = halfcar_tune.evaluate(scenario=str(p))
    assert halfcar_tune.evaluate(scenario=str(p)) == first
    p.write_text("[road]\nspeed = 35.25\n")  # another size, perhaps the same time
    second = halfcar_tune.evaluate(scenario=str(p))
    assert second["x"] != pytest.approx(first["x"], rel=1e-3)
    assert load_scenario(p).road.speed == 35.25
    stat = p.stat()
    p.write_text("[road]\nspeed = 30.00\n")  # the same size, a later time
    os.utime(p, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    third = halfcar_tune.evaluate(scenario=p)
    assert third["x"] != pytest.approx(second["x"], rel=1e-3)
    assert load_scenario(p).road.speed == 30.0


def test_passive_has_no_force_and_adm_lowers_accelerations(plant) -> None:
    """Passive forces are zero; the design penalising accelerations lowers them."""
    passive = evaluate_design(plant, make_design(plant, "passive")).x90
    adm = evaluate_design(plant, make_design(plant, "adm")).x90
    assert passive["f1"] == 0 and passive["f2"] == 0
    assert adm["xp1_acc"] < passive["xp1_acc"] and adm["xp2_acc"] < passive["xp2_acc"]


def test_adm_acceleration_ratios_near_the_paper() -> None:
    """With the 0.2 m/s^2 reading, ADM/CM of the passenger accelerations are within 10 % of
    the paper's 0.301 and 0.453 (Table 4); with 0.2 % g they are far off."""
    from halfcar_tune.study.tables.baseline import acceleration_ratios

    df = acceleration_ratios(prepare("paper").scenario).set_index("preset")
    assert df.loc["paper", "xp1_acc adm/cm"] == pytest.approx(0.301, rel=0.1)
    assert df.loc["paper", "xp2_acc adm/cm"] == pytest.approx(0.453, rel=0.1)
    assert df.loc["paper-literal", "xp1_acc adm/cm"] < 0.5 * 0.301
