"""The law the car runs (clip and anti-windup) and its balanced realisation: against the
linear controller, against the time-domain simulation's own sums, and in float32."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from halfcar_tune.compute.controller_law import (
    BALANCED,
    balanced_law,
    law_of,
    precision_error,
    run_law,
)
from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.nonlinear import hardware_of
from halfcar_tune.compute.nonlinear_sampled import simulate_sampled
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.events import RoadEvent, event_profile
from halfcar_tune.model.road import generate_profile, resample_profile
from halfcar_tune.study.problem.objectives import lqg_controller, sampled_plant

pytestmark = pytest.mark.xdist_group("controller_law")


@pytest.fixture(scope="module")
def loop():
    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    ctrl = lqg_controller(plant, "adm", plant.scenario.weights, sp)
    return plant, sp, ctrl


def _sensor_record(plant, sp, ctrl, seed: int, max_force: float = 500.0):
    """Sensor samples of the car on a random road (20 s) with the law clipped at
    ``max_force``, and the simulation's result."""
    hw = hardware_of(plant)
    hw = type(hw)(max_force=(max_force, max_force), bandwidth=hw.bandwidth, travel=hw.travel,
                  stop_stiffness=hw.stop_stiffness, static_load=hw.static_load)
    T = sp.sample_time
    rng = np.random.default_rng(seed)
    fine = generate_profile(plant.scenario.road, wheelbase=plant.car.params.wheelbase,
                            duration=20.0, dt=T / 16, rng=rng)
    r = simulate_sampled(plant, ctrl, sp, resample_profile(fine, T / 4), rng=rng,
                         hardware=hw, law=law_of(ctrl, hw.max_force), keep_sensors=True)
    return r


def test_without_a_clip_the_law_is_the_linear_controller(loop) -> None:
    ctrl = loop[2]
    y = np.random.default_rng(0).standard_normal((400, len(ctrl.inputs))) * 1e-2
    law = law_of(ctrl, (1e12, 1e12))
    # (the design's coordinates sum terms of 1e6 N to a few N: the order of the sums, C's
    # here and BLAS's in simulate, moves the command by 1e-8 N)
    np.testing.assert_allclose(run_law(law, y).command, ctrl.simulate(y), rtol=1e-9,
                               atol=1e-7)
    A, B, _, _ = law.linear()
    np.testing.assert_allclose(A, ctrl.A, rtol=0, atol=1e-12 * np.abs(ctrl.A).max())
    np.testing.assert_allclose(B, ctrl.B, rtol=0, atol=1e-12 * np.abs(ctrl.B).max())


def test_the_estimator_is_fed_the_clipped_command(loop) -> None:
    """With one sample of delay the controller keeps its last commands in its state (its
    filter predicts from them): under the law those entries are the clipped commands, not
    the demand, whenever the demand exceeds the clip."""
    ctrl = loop[2]
    assert ctrl.delay_samples == 1 and ctrl.buffer >= 1
    y = np.random.default_rng(1).standard_normal((300, len(ctrl.inputs))) * 0.5
    law = law_of(ctrl, (80.0, 80.0))
    rows = np.flatnonzero(np.abs(law.G).sum(axis=1))  # the buffer's newest entry
    np.testing.assert_array_equal(law.G[rows], np.eye(2))
    x = np.zeros(law.states)
    clipped = 0
    for k in range(y.shape[0]):
        run = run_law(law, y[k:k + 1], x)
        x = run.state
        np.testing.assert_allclose(x[rows], run.command[0], rtol=1e-12, atol=1e-9)
        clipped += int(np.any(np.abs(run.demand[0]) > 80.0))
        assert np.all(np.abs(run.command[0]) <= 80.0)
    assert clipped > 30  # the clip acted


@pytest.mark.parametrize("seed", [0, 1])
def test_the_simulation_runs_the_same_law(loop, seed) -> None:
    """The time-domain simulation's controller (numba) and :func:`run_law` on the sensor
    samples it read give the same demand, sample for sample, with the clip acting (150 N
    actuators): the two implementations of the law agree to 1e-6 N."""
    plant, sp, ctrl = loop
    r = _sensor_record(plant, sp, ctrl, seed, max_force=150.0)
    assert not r.diverged and r.saturated_fraction[0] > 0.01
    y = r.sensor_samples
    assert y is not None and y.shape == (r.t.size // 4 + 1, len(ctrl.inputs))
    demand = run_law(law_of(ctrl, (150.0, 150.0)), y).demand
    d = ctrl.delay_samples
    acting = r.outputs["f1_cmd"][::4], r.outputs["f2_cmd"][::4]
    for j in range(2):  # the demand of sample k acts from sample k + d
        np.testing.assert_allclose(acting[j][d:], demand[:-d, j], rtol=0, atol=1e-6)


def test_the_balanced_law_is_the_same_law_and_balanced(loop) -> None:
    plant, sp, ctrl = loop
    r = _sensor_record(plant, sp, ctrl, 2)
    law = law_of(ctrl, (500.0, 500.0))
    bal, hsv = balanced_law(law)
    assert bal.realisation == BALANCED and hsv.size == law.states
    assert bal.states == law.states
    ref = run_law(law, r.sensor_samples).command
    np.testing.assert_allclose(run_law(bal, r.sensor_samples).command, ref, rtol=0, atol=1e-5)
    A, B, C, _ = bal.linear()
    Bw = np.hstack([B, bal.G * 500.0])
    Wc = sla.solve_discrete_lyapunov(A, Bw @ Bw.T)
    Wo = sla.solve_discrete_lyapunov(A.T, C.T @ C)
    # balanced to the precision the design's coordinates allow (entries to 1e9): each
    # Gramian's diagonal is the Hankel singular values within 1e-4 of the largest
    big = hsv > 1e-3 * hsv[0]
    np.testing.assert_allclose(np.diag(Wc)[big], hsv[big], rtol=1e-4)
    np.testing.assert_allclose(np.diag(Wo)[big], hsv[big], rtol=1e-4)
    for W in (Wc, Wo):
        np.testing.assert_allclose(np.diag(W), hsv, rtol=0, atol=1e-4 * hsv[0])
    off = np.abs(Wc - np.diag(np.diag(Wc)))[np.ix_(big, big)].max()
    assert off <= 1e-5 * hsv[0]


@pytest.mark.parametrize("seed", [3, 4])
def test_float32_needs_the_balanced_realisation(loop, seed) -> None:
    """In float32 the design coordinates (entries to 1e9) err by more than 0.1 N on a 20 s
    road; the balanced realisation by less than 0.1 N (the export's target)."""
    plant, sp, ctrl = loop
    y = _sensor_record(plant, sp, ctrl, seed).sensor_samples
    law = law_of(ctrl, (500.0, 500.0))
    bal, _ = balanced_law(law)
    assert precision_error(law, y).max() > 0.1
    assert precision_error(bal, y, reference=law).max() <= 0.1


def test_bad_arguments_are_refused(loop) -> None:
    _, _, ctrl = loop
    with pytest.raises(ParameterError, match="max_force"):
        law_of(ctrl, (500.0, -1.0))
    from dataclasses import replace

    with pytest.raises(ParameterError, match="command_input"):
        law_of(replace(ctrl, command_input=np.zeros((0, 2))), (500.0, 500.0))
    law = law_of(ctrl, (500.0, 500.0))
    with pytest.raises(ParameterError, match="precision"):
        run_law(law, np.zeros((2, len(ctrl.inputs))), precision="float16")
    with pytest.raises(ParameterError, match="sensor samples"):
        run_law(law, np.zeros((2, 3)))


def test_a_step_road_with_the_clip_stays_within_the_clip(loop) -> None:
    """A 5 cm step at the scenario's speed with the law's clip at 500 N: every command the
    law sends is within 500 N (the demand may exceed it)."""
    plant, sp, ctrl = loop
    prof = event_profile(RoadEvent("step"), wheelbase=plant.car.params.wheelbase, speed=20.0,
                         dt=sp.sample_time / 16, lead=0.1, tail=2.0)
    r = simulate_sampled(plant, ctrl, sp, resample_profile(prof, sp.sample_time / 4),
                         rng=np.random.default_rng(0), noise=False, keep_sensors=True)
    run = run_law(law_of(ctrl, (500.0, 500.0)), r.sensor_samples)
    assert np.abs(run.command).max() <= 500.0


@pytest.mark.parametrize("seed", [5, 6])
def test_the_closed_loop_of_the_law_has_the_exact_statistics(loop, seed) -> None:
    """The closed loop of :mod:`~halfcar_tune.compute.law_loop` (the sampled car, its delay,
    the held force the accelerometers see, the law without a clip) over 120 s after 5 s of
    start: the force's
    sample standard deviation is the exact covariance's (evaluate_lqg) within 4 standard
    errors of 6 blocks plus 2 %; and the balanced law in float32 follows the design's law in
    float64 within 0.1 N in closed loop."""
    from halfcar_tune.compute.evaluate import LAMBDA90
    from halfcar_tune.compute.law_loop import (
        closed_loop_commands,
        closed_loop_precision_error,
        loop_noise,
    )
    from halfcar_tune.compute.lqg_statistics import evaluate_lqg

    _, sp, ctrl = loop
    exact = evaluate_lqg(sp, ctrl).x90
    law = law_of(ctrl, (1e9, 1e9))
    u = closed_loop_commands(sp, law, loop_noise(sp, 125.0, np.random.default_rng(seed)))
    blocks = u[2500:].reshape(6, -1, 2).std(axis=1)  # after 5 s of start
    for j, name in enumerate(("f1", "f2")):
        want = exact[name] / LAMBDA90
        se = blocks[:, j].std(ddof=1) / np.sqrt(6)
        assert abs(blocks[:, j].mean() - want) <= 4 * se + 0.02 * want, name
    design = law_of(ctrl, (500.0, 500.0))
    bal, _ = balanced_law(design)
    err = closed_loop_precision_error(sp, bal, reference=design,
                                      rng=np.random.default_rng(seed))
    assert err.max() <= 0.1
