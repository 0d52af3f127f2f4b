"""The nonlinear time-domain simulator against the linear simulator and closed-form cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla
from numpy.testing import assert_allclose

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import make_design
from halfcar_tune.compute.nonlinear import (
    Hardware,
    Nonlinearities,
    hardware_of,
    simulate_nonlinear,
)
from halfcar_tune.compute.simulate import simulate_on_profile
from halfcar_tune.errors import EvaluationError, ParameterError
from halfcar_tune.model.road import RoadProfile, generate_profile

DT = 5e-4


def _flat(n: int, y1: float = 0.0, y2: float = 0.0) -> RoadProfile:
    t = np.arange(n) * DT
    return RoadProfile(t=t, y1=np.full(n, y1), y2=np.full(n, y2), dt=DT, delay_steps=1,
                       speed=20.0)


def _affine_solution(A, b, x0, t):
    """Exact ``x(t)`` of ``x' = A x + b`` from ``x0`` at the times ``t``."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A, b
    z0 = np.append(x0, 1.0)
    return np.array([(sla.expm(M * tk) @ z0)[:n] for tk in t])


def _states(r, n_steps):
    return np.column_stack([r.outputs[v][:n_steps] for v in ("x", "theta", "xp1", "xp2",
                                                              "xt1", "xt2")])


@pytest.mark.parametrize("method", ["adm", "cm"])
def test_linear_agreement_with_the_linear_simulator(plant, method: str) -> None:
    """Every nonlinearity off: the same exact discretisation as compute/simulate.py on the
    same road (the plant's responses to 1e-9 of their peak). The Wk-weighted accelerations
    differ by the hold of the acceleration into the Wk filter (linear between samples here,
    the exact continuous response there): within 1e-4 of their peak at 0.5 ms."""
    d = make_design(plant, method)
    road = generate_profile(plant.scenario.road, wheelbase=plant.car.params.wheelbase,
                            duration=8.0, dt=DT, rng=np.random.default_rng(5))
    lin = simulate_on_profile(plant, d, road, settle=0.0)
    x0 = plant.car.G[:, 2:] @ np.array([road.y1[0], road.y2[0]])  # its zeta = 0 start
    r = simulate_nonlinear(plant, d.K, road, switches=Nonlinearities.none(), x0=x0)
    for v in VARIABLES:
        a, b = lin.outputs[v], r.outputs[v]
        tol = 1e-4 if v.endswith("_wk") else 1e-9
        assert np.max(np.abs(a - b)) <= tol * np.max(np.abs(a)), v
    assert r.saturated_fraction == (0.0, 0.0) and r.lift_off_fraction == (0.0, 0.0)
    assert not r.diverged


def _spring_gain(plant, k: float) -> np.ndarray:
    """``u = -K x`` as a spring of ``k`` N/m along each suspension (a stable loop)."""
    p = plant.car.params
    K = np.zeros((2, 12))
    K[0, [0, 1, 4]] = k * np.array([1.0, p.b1, -1.0])
    K[1, [0, 1, 5]] = k * np.array([1.0, -p.b2, -1.0])
    return K


def test_saturated_actuators_give_exactly_max_force(plant) -> None:
    """Body 5 cm below equilibrium, a 1e5 N/m spring-like gain: a demand of about 5000 N
    each at first and above the limit for the whole 0.1 s. The forces are exactly 500 N and
    the states are the open-loop plant's under a constant 500 N pair (closed form)."""
    K = _spring_gain(plant, 1e5)
    hw = hardware_of(plant)
    assert hw.max_force == (500.0, 500.0)
    x0 = np.zeros(12)
    x0[0] = -0.05
    n = 201
    r = simulate_nonlinear(plant, K, _flat(n), x0=x0,
                           switches=Nonlinearities(lift_off=False, stops=False))
    assert r.saturated_fraction == (1.0, 1.0)
    assert np.all(r.outputs["f1_cmd"] > 500) and np.all(r.outputs["f2_cmd"] > 500)
    assert np.all(r.outputs["f1"] == 500.0) and np.all(r.outputs["f2"] == 500.0)
    car = plant.car
    exact = _affine_solution(car.A, car.B @ np.array([500.0, 500.0]), x0, r.t)
    assert_allclose(_states(r, n), exact[:, :6], rtol=0, atol=1e-10)


def test_first_order_lag_under_saturation(plant) -> None:
    """A 10 Hz lag from zero force with the command saturated: ``f = 500 (1 - e^{-w t})``,
    ``w = 2 pi 10`` (closed form)."""
    K = _spring_gain(plant, 1e5)
    hw = hardware_of(plant)
    hw = Hardware(max_force=hw.max_force, bandwidth=10.0, travel=None,
                  stop_stiffness=(0.0, 0.0), static_load=hw.static_load)
    x0 = np.zeros(14)
    x0[0] = -0.05
    r = simulate_nonlinear(plant, K, _flat(201), x0=x0, hardware=hw,
                           switches=Nonlinearities(lift_off=False))
    assert r.saturated_fraction == (1.0, 1.0)
    expected = 500.0 * (1 - np.exp(-2 * math.pi * 10.0 * r.t))
    assert_allclose(r.outputs["f1"], expected, rtol=0, atol=1e-9)
    assert_allclose(r.outputs["f2"], expected, rtol=0, atol=1e-9)


def test_lift_off_closed_form(plant) -> None:
    """The front road drops 0.5 m under the passive car at rest: the front tyre carries
    nothing for the next 50 ms, the axle starts falling at ``N1 / m_t1`` (the static load over
    the axle mass: the compressed spring pushes it down as gravity does) and the states are
    those of the car without its front tyre under the constant ``-N1`` (closed form)."""
    car = plant.car
    hw = hardware_of(plant)
    n = 101
    # without the stops: the axle falls past the 8 cm front stop after 41 ms
    r = simulate_nonlinear(plant, np.zeros((2, 12)), _flat(n, y1=-0.5), hardware=hw,
                           switches=Nonlinearities(stops=False))
    assert r.lift_off_fraction == (1.0, 0.0)
    assert np.all(r.outputs["tyre_force1"] == 0.0)
    assert_allclose(r.outputs["tyre_force2"], hw.static_load[1], rtol=1e-3)  # body moves
    p = car.params
    A = car.A.copy()
    A[car.index("xt1_dot"), car.index("xt1")] += p.k_t1 / p.m_t1
    A[car.index("xt1_dot"), car.index("xt1_dot")] += p.c_t1 / p.m_t1
    b = np.zeros(12)
    b[car.index("xt1_dot")] = -hw.static_load[0] / p.m_t1
    exact = _affine_solution(A, b, np.zeros(12), r.t)
    assert_allclose(_states(r, n), exact[:, :6], rtol=0, atol=1e-10)
    # the fall starts at N1 / m_t1 (about 93 m/s^2): xt1 ~ -N1 t^2 / (2 m_t1) at 1 ms
    assert r.outputs["xt1"][2] == pytest.approx(-hw.static_load[0] / p.m_t1 * 1e-3**2 / 2,
                                                rel=1e-2)


def test_end_stop_closed_form(plant) -> None:
    """The passive body pushed 10 cm down, 2 cm past 8 cm stops of 1e6 N/m: in contact the
    stop adds its stiffness along each suspension and ``+k_s L`` (closed form), and the
    recorded stop force is ``-k_s (travel + L)``."""
    car = plant.car
    hw0 = hardware_of(plant)
    ks, L = 1e6, 0.08
    hw = Hardware(max_force=hw0.max_force, bandwidth=None, travel=(L, L),
                  stop_stiffness=(ks, ks), static_load=hw0.static_load)
    x0 = np.zeros(12)
    x0[0] = -0.10
    n = 11  # 5 ms: both stops stay engaged
    r = simulate_nonlinear(plant, np.zeros((2, 12)), _flat(n), x0=x0, hardware=hw)
    assert r.stop_fraction == (1.0, 1.0) and r.stop_hits == (1, 1)
    travel = np.column_stack([r.outputs["travel1"], r.outputs["travel2"]])
    assert np.all(travel < -L)
    assert_allclose(r.outputs["stop_force1"], -ks * (travel[:, 0] + L), rtol=1e-12)
    p = car.params
    rows = np.zeros((2, 12))
    rows[0, [0, 1, 4]] = [1.0, p.b1, -1.0]
    rows[1, [0, 1, 5]] = [1.0, -p.b2, -1.0]
    A = car.A - car.B @ (ks * rows)
    b = car.B @ np.array([-ks * L, -ks * L])
    exact = _affine_solution(A, b, x0, r.t)
    assert_allclose(_states(r, n), exact[:, :6], rtol=0, atol=1e-10)


def test_tyre_force_is_never_negative_and_switches_work(plant) -> None:
    """A very rough road (Gd 1000 x the design road's) under the passive car: with lift-off the
    recorded tyre force is max(0, static load + linear tyre force); without it, the linear
    force goes negative."""
    from dataclasses import replace

    road_params = replace(plant.scenario.road, gd_n0=plant.scenario.road.gd_n0 * 1000)
    road = generate_profile(road_params, wheelbase=plant.car.params.wheelbase, duration=20.0,
                            dt=DT, rng=np.random.default_rng(2))
    K = np.zeros((2, 12))
    on = simulate_nonlinear(plant, K, road, settle=1.0)
    off = simulate_nonlinear(plant, K, road, settle=1.0, switches=Nonlinearities.none())
    assert min(on.lift_off_fraction) > 0.001
    assert off.lift_off_fraction == (0.0, 0.0)
    assert np.min(on.outputs["tyre_force1"]) == 0.0
    assert np.min(off.outputs["tyre_force1"]) < 0.0
    assert np.all(on.outputs["tyre_force2"] >= 0.0)


def test_unstable_loop_and_bad_options(plant) -> None:
    with pytest.raises(EvaluationError, match="unstable"):
        simulate_nonlinear(plant, -_spring_gain(plant, 1e6), _flat(10))
    with pytest.raises(ParameterError, match="record_every"):
        simulate_nonlinear(plant, np.zeros((2, 12)), _flat(10), record_every=0)
