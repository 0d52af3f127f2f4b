"""The robust LQG structure (recovery, washout, travel stiffness): its static gain by
construction, its covariance against a simulation of the loop stepped apart, and what it
buys on Table 5's weights (issue 28's margins, slowest mode and static load)."""

from __future__ import annotations

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.lqg import lqg_design
from halfcar_tune.compute.lqg_statistics import closed_loop, evaluate_lqg
from halfcar_tune.compute.robust_lqg import recovered_plant, structured_lqg_design
from halfcar_tune.compute.robustness import lqg_robustness, robustness_constraints
from halfcar_tune.compute.static import controller_dc_gain
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.lqg_structure import LqgStructure, parse_lqg_structure
from halfcar_tune.model.robustness import Robustness
from halfcar_tune.study.problem.objectives import lqg_problem, sampled_plant

ROBUST = LqgStructure(recovery_force=316.0, washout=0.3, travel_stiffness=1e4)
LIMITS = Robustness(min_disk_margin=0.67, max_time_constant=4.0, load_travel_ratio=1.0,
                    load_force=450.0, offset_force=100.0)


@pytest.fixture(scope="module")
def setup():
    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    return plant, sp, lqg_problem(plant, "adm", plant.scenario.weights)


def _dc(ctrl, sp):
    Cc = ctrl.apply_row if sp.delay_samples else ctrl.C
    Dc = np.zeros((2, sp.Cy.shape[0])) if sp.delay_samples else ctrl.D
    return controller_dc_gain(ctrl.A, ctrl.B, Cc, Dc)


def test_the_washed_controller_has_only_the_travel_stiffness_at_rest(setup) -> None:
    plant, sp, prob = setup
    K0 = _dc(structured_lqg_design(sp, prob, ROBUST), sp)
    expect = np.zeros_like(K0)
    expect[0, sp.meas.names.index("travel1")] = -1e4
    expect[1, sp.meas.names.index("travel2")] = -1e4
    np.testing.assert_allclose(K0, expect, atol=1e-6)
    # the plain controller's static gain on the travels all but cancels the springs
    K0p = _dc(lqg_design(sp, prob), sp)
    assert K0p[0, sp.meas.names.index("travel1")] > 0.5 * plant.scenario.vehicle.k1


def test_recovery_changes_the_filter_not_the_truth(setup) -> None:
    _, sp, _ = setup
    sp2 = recovered_plant(sp, 316.0)
    np.testing.assert_array_equal(sp2.Phi, sp.Phi)
    extra = 316.0 ** 2 * sp.Gam @ sp.Gam.T
    np.testing.assert_allclose(sp2.Qw - sp.Qw, extra, rtol=1e-9, atol=1e-12 * np.abs(extra).max())
    assert recovered_plant(sp, 316.0) is sp2  # cached


@pytest.mark.parametrize("seed", [5, 6])
def test_the_robust_loop_is_the_loop_stepped_apart(setup, seed: int) -> None:
    """closed_loop() of a controller that is not plain is the truth and the controller
    stepped apart (as test_lqg's simulation does, without noise, from a random state): the
    same trajectory to 1e-9 over 2 s; so its covariance is the whole loop's Lyapunov
    solution, which test_lqg checks against the structured solve and a simulation."""
    _, sp, prob = setup
    ctrl = structured_lqg_design(sp, prob, ROBUST)
    assert not ctrl.plain
    Acl, *_ = closed_loop(sp, ctrl)
    rng = np.random.default_rng(seed)
    nz = sp.Phi.shape[0]
    z = rng.standard_normal(nz) * 1e-3
    xc = rng.standard_normal(ctrl.A.shape[0]) * 1e-3
    zeta = np.r_[z, xc]
    a_prev = None
    for _ in range(1000):
        held = ctrl.held_row @ xc
        if a_prev is not None:  # the filter is fed the force applied: washed, stiffened
            np.testing.assert_allclose(held, a_prev, rtol=1e-12, atol=1e-15)
        y = sp.Cy @ z + sp.Dy @ held
        a = ctrl.C @ xc + ctrl.D @ y if sp.delay_samples == 0 else ctrl.apply_row @ xc
        a_prev = a
        z, xc = sp.Phi @ z + sp.Gam @ a, ctrl.A @ xc + ctrl.B @ y
        zeta = Acl @ zeta
        np.testing.assert_allclose(np.r_[z, xc], zeta, rtol=1e-9,
                                   atol=1e-9 * float(np.abs(zeta).max()))
    ev = evaluate_lqg(sp, ctrl)
    assert ev.spectral_radius == pytest.approx(float(np.abs(np.linalg.eigvals(Acl)).max()))


def test_table5_robust_lqg_meets_the_structural_limits(setup) -> None:
    """Table 5's weights: the plain LQG fails every robustness limit; the robust structure
    meets all but the disk margin (0.62 of 0.67), at a cost in comfort of about 30 %."""
    _, sp, prob = setup
    plain = lqg_robustness(sp, lqg_design(sp, prob))
    assert plain.disk_margin.alpha < 0.01 and plain.time_constant > 7.5
    ctrl = structured_lqg_design(sp, prob, ROBUST)
    m = lqg_robustness(sp, ctrl)
    bad = {k for k, v in robustness_constraints(m, LIMITS).items() if v > 0}
    assert bad == {"disk_margin"}
    assert m.disk_margin.alpha == pytest.approx(0.62, abs=0.01)
    assert m.time_constant < 2.5 and m.stable_gain_range
    comfort = max(evaluate_lqg(sp, ctrl).x90[v] for v in ("xp1_acc", "xp2_acc")) / 0.2
    assert comfort == pytest.approx(0.622, abs=0.005)


def test_the_lqg_table_refuses_bad_values() -> None:
    with pytest.raises(ParameterError, match=r"lqg\.washout must be in \[0, 10\] Hz"):
        parse_lqg_structure({"washout": 50.0})
    with pytest.raises(ParameterError, match=r"unknown key lqg\.gain"):
        parse_lqg_structure({"gain": 1.0})
    with pytest.raises(ParameterError, match="recovery_force must be a number"):
        parse_lqg_structure({"recovery_force": "high"})
    assert not parse_lqg_structure(None).any
