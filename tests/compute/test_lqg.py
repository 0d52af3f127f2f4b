"""The sampled LQG loop: discretisation, the three checks of its statistics, the controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import evaluate_design, make_design, prepare
from halfcar_tune.compute.lqg import lqg_design
from halfcar_tune.compute.lqg_statistics import closed_loop, evaluate_lqg
from halfcar_tune.compute.sampled import (
    Measurements,
    cost_quadrature,
    sample_plant,
    sampled_cost,
    van_loan_noise,
)
from halfcar_tune.errors import EvaluationError
from halfcar_tune.model.sensors import SensorSet


def _all_states(plant, noise: float = 1e-6) -> Measurements:
    """A test-only sensor set: every plant state, with tiny noise [SI / sqrt(Hz)]."""
    ns = plant.aug.blocks["delay"].stop
    C = np.zeros((12, ns))
    C[:, :12] = np.eye(12)
    return Measurements(tuple(f"s{i}" for i in range(12)), ("-",) * 12, C, np.zeros((12, 2)),
                        np.zeros(12), np.full(12, noise))


# ----------------------------------------------------------------------------- (c) closed form


@pytest.mark.parametrize(("a", "T"), [(3.5, 1e-3), (3.5, 0.2), (100.0, 2e-3)])
def test_van_loan_of_the_road_filter_is_exact(a: float, T: float) -> None:
    """First-order road filter r' = -a r + xi: q = W (1 - e^{-2 a T}) / (2 a)."""
    W = 2.7e-4
    Phi, Q = van_loan_noise(np.array([[-a]]), np.array([1.0]), W, T)
    assert Phi[0, 0] == pytest.approx(math.exp(-a * T), rel=1e-14)
    assert Q[0, 0] == pytest.approx(W * (1 - math.exp(-2 * a * T)) / (2 * a), rel=1e-12)
    # its stationary variance, the continuous W / (2 a), is kept exactly by the sampling
    assert Q[0, 0] / (1 - Phi[0, 0] ** 2) == pytest.approx(W / (2 * a), rel=1e-12)


def test_sampled_cost_quadrature_matches_van_loan(plant) -> None:
    sp = sample_plant(plant, _all_states(plant), sample_rate=100, delay_samples=0,
                      actuator_bandwidth=15.0, wk=False)
    rng = np.random.default_rng(3)
    L = rng.standard_normal((16, 16))
    Mc = L @ L.T
    Phit, w = cost_quadrature(sp.Fx, sp.Gx, sp.sample_time)
    quad = np.einsum("j,jba,bc,jcd->ad", w, Phit, Mc, Phit)
    exact = sampled_cost(sp.Fx, sp.Gx, Mc, sp.sample_time)
    np.testing.assert_allclose(quad, exact, rtol=1e-11, atol=1e-11 * np.abs(exact).max())


# ----------------------------------------------------------------------------- (a) limit case


def test_converges_to_continuous_state_feedback(plant) -> None:
    """Every state measured (noise 1e-6), ideal actuator, no delay: the at-sample x90 approach
    the continuous state-feedback x90 at first order in T (measured worst relative error over
    the 16 responses: 5.2e-2 at 200 Hz, 1.0e-2 at 1 kHz, 2.0e-3 at 5 kHz)."""
    d = make_design(plant, "adm")
    ref = evaluate_design(plant, d).x90
    errs = []
    for fs in (200, 1000, 5000):
        sp = sample_plant(plant, _all_states(plant), sample_rate=fs, delay_samples=0)
        ev = evaluate_lqg(sp, lqg_design(sp, d))
        errs.append(max(abs(ev.x90[v] / ref[v] - 1) for v in ref))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 3e-3
    # first order: the error falls about fivefold per fivefold rate
    assert 3.5 < errs[0] / errs[1] < 7 and 3.5 < errs[1] / errs[2] < 7


# ----------------------------------------------------------------------------- (b) simulation


def _simulate(sp, ctrl, steps: int, rng: np.random.Generator) -> np.ndarray:
    """Truth and controller stepped apart (not through closed_loop): the sampled responses."""
    nz = sp.Phi.shape[0]
    lam, V = np.linalg.eigh(sp.Qw)
    Lw = V * np.sqrt(np.clip(lam, 0, None))
    sv = np.sqrt(sp.Rv)
    z = np.zeros(nz)
    xc = np.zeros(ctrl.A.shape[0])
    out = np.nan_to_num(sp.out)
    resp = np.empty((steps, out.shape[0]))
    f_rows = list(sp.plant.aug.force_rows)
    w_all = rng.standard_normal((steps, nz)) @ Lw.T
    v_all = rng.standard_normal((steps, sv.size)) * sv
    for k in range(steps):
        h = ctrl.held_row @ xc
        y = sp.Cy @ z + sp.Dy @ h + v_all[k]
        u = ctrl.C @ xc + ctrl.D @ y
        a = u if sp.delay_samples == 0 else ctrl.apply_row @ xc
        r = out @ z
        if sp.force_is_command:
            r[f_rows] = a
        resp[k] = r
        z = sp.Phi @ z + sp.Gam @ a + w_all[k]
        xc = ctrl.A @ xc + ctrl.B @ y
    return resp


def _check_against_simulation(seed: int, steps: int, batches: int, limit: float) -> None:
    plant = prepare("paper-sensors")
    sp = sample_plant(plant, plant.scenario.sensors, wk=False)
    ctrl = lqg_design(sp, make_design(plant, "adm"))
    ev = evaluate_lqg(sp, ctrl)
    resp = _simulate(sp, ctrl, steps + 5000, np.random.default_rng(seed))[5000:]
    var = np.array([ev.x90[v] for v in ev.x90]) ** 2 / 1.6448536269514722 ** 2
    # batch means of the squared responses (batches of 20 s and more: the filter's slowest
    # error mode, the absolute heights seen through accelerometers, lasts about 8 s)
    sq = resp ** 2
    means = sq.reshape(batches, -1, sq.shape[1]).mean(axis=1)
    est, se = means.mean(axis=0), means.std(axis=0, ddof=1) / math.sqrt(batches)
    finite = np.isfinite(var)
    z = np.abs(est[finite] - var[finite]) / se[finite]
    assert z.max() < limit, z


@pytest.mark.parametrize("seed", [1, 2])
def test_covariance_matches_a_simulation_of_the_loop(seed: int) -> None:
    """paper-sensors (500 Hz, one sample of delay): 100 s of the loop in 5 batches, within
    5.5 standard errors (Student t, 4 degrees of freedom: p = 0.005)."""
    _check_against_simulation(seed, 50_000, 5, 5.5)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 4])
def test_covariance_matches_a_long_simulation(seed: int) -> None:
    """800 s in 40 batches, within 4 standard errors (measured: within 2 %)."""
    _check_against_simulation(seed, 400_000, 40, 4.0)


# ----------------------------------------------------------------------------- loop, controller


@pytest.mark.parametrize(("delay", "bw"), [(0, None), (1, None), (2, 20.0), (0, 15.0)])
def test_closed_loop_radius_and_controller_form(delay: int, bw: float | None) -> None:
    plant = prepare("paper-sensors")
    s = plant.scenario.sensors
    sp = sample_plant(plant, SensorSet(noise=s.noise, sample_rate=500, delay_samples=delay),
                      actuator_bandwidth=bw, wk=False)
    ctrl = lqg_design(sp, make_design(plant, "adm"))
    ev = evaluate_lqg(sp, ctrl)
    Acl, *_ = closed_loop(sp, ctrl)
    assert ev.spectral_radius == pytest.approx(np.abs(np.linalg.eigvals(Acl)).max(), rel=1e-9)
    assert all(v > 0 for k, v in ev.x90.items() if not k.endswith("_wk"))
    # the stationary covariance solves the discrete Lyapunov equation (to rounding: the
    # loop mixes metres and newtons, so the scale is ||Acl||^2 max|X|)
    res = ev.Acl @ ev.X @ ev.Acl.T + ev.Qcl - ev.X
    scale = np.linalg.norm(ev.Acl) ** 2 * np.abs(ev.X).max()
    assert np.abs(res).max() < 1e-12 * scale


def test_continuous_gain_sampled_slowly_is_unstable() -> None:
    """The issue's finding: a wide-band continuous design under a 100 Hz zero-order hold."""
    from halfcar_tune.model.scenario import Weights

    plant = prepare("paper-sensors")
    d = make_design(plant, "adm", Weights(f1=1e-3, f2=1e-3, xp1_acc=1e3, xp2_acc=1e3))
    s = plant.scenario.sensors
    sp = sample_plant(plant, SensorSet(noise=s.noise, sample_rate=100), wk=False)
    with pytest.raises(EvaluationError, match=r"unstable \(spectral radius \d"):
        evaluate_lqg(sp, lqg_design(sp, d, gain="continuous"))
    evaluate_lqg(sp, lqg_design(sp, d))  # the discrete design of the same weights is stable


# ----------------------------------------------------------------------------- block solve


def _scaled_residual(ev) -> float:
    """``max |Acl X Acl' + Qcl - X|_ij / sqrt(X_ii X_jj)``: the Lyapunov residual in the
    units of each pair of states (metres, newtons and m/s^2 mixed)."""
    d = np.sqrt(np.abs(np.diag(ev.X)))
    d = np.maximum(d, 1e-30 * d.max())
    res = ev.Acl @ ev.X @ ev.Acl.T + ev.Qcl - ev.X
    return float((np.abs(res) / d[:, None] / d[None, :]).max())


@pytest.mark.parametrize("wk", [True, False])
@pytest.mark.parametrize(("delay", "bw"), [(1, None), (0, None), (2, 20.0), (0, 15.0)])
def test_block_covariance_equals_the_full_solve(delay: int, bw: float | None,
                                                wk: bool) -> None:
    """The covariance by blocks (error block cached, regulator block, Wk block) against the
    doubling of the whole loop, on Table 5's weights and two random ones.

    The loop's Lyapunov equation is ill-conditioned (an error mode at 0.99975 per sample,
    gains of 1e5 N/m beside micrometre errors): the full doubling's residual, per pair of
    states, is about 1e-6, the block solve's about 1e-7, and the two x90 agree to 1e-4
    (measured worst 9e-5 over these cases), not to 1e-9: the full solve is the less accurate
    of the two, so the block solve is checked by its residual too.
    """
    from halfcar_tune.model.scenario import Weights

    plant = prepare("paper-sensors")
    s = plant.scenario.sensors
    sp = sample_plant(plant, SensorSet(noise=s.noise, sample_rate=500, delay_samples=delay),
                      actuator_bandwidth=bw, wk=wk)
    rng = np.random.default_rng(7 + delay)
    names = ("x", "theta", "xp1", "xp2", "xt1", "xt2", "xp1_acc", "xp2_acc", "f1", "f2")
    cases = [None] + [Weights(**{k: float(10 ** rng.uniform(-2, 2)) for k in names})
                      for _ in range(2)]
    for w in cases:
        ctrl = lqg_design(sp, make_design(plant, "adm", w))
        fast = evaluate_lqg(sp, ctrl)
        full = evaluate_lqg(sp, ctrl, method="full")
        for k, v in full.x90.items():
            if math.isfinite(v):
                assert fast.x90[k] == pytest.approx(v, rel=3e-4), k
        assert _scaled_residual(fast) < max(3 * _scaled_residual(full), 1e-7)
