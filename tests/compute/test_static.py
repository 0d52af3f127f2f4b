"""Static loads and sensor offsets: the closed form of compute/static.py against the steady state
of the whole loop (the 12-state closed loop for state feedback; the sampled loop with its
filter, delay and applied-force memory for LQG), and against the passive car's stiffness."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from halfcar_tune.compute import static as st
from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import make_design, prepare
from halfcar_tune.compute.lqg import lqg_design
from halfcar_tune.compute.sampled import _continuous_truth, zoh
from halfcar_tune.model.loads import LOAD_CASES, StaticLoad
from halfcar_tune.model.sensors import SENSORS, sensor_coefficients
from halfcar_tune.study.problem.objectives import lqg_problem, sampled_plant


@pytest.fixture(scope="module")
def lqg():
    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    return plant, sp, lqg_design(sp, lqg_problem(plant, "adm", plant.scenario.weights))


def _load_input(car, F):
    """The load as an input of x' = A x + B f + b: [0; M^-1 F]."""
    return np.r_[np.zeros(6), np.linalg.solve(car.M, F)]


def test_the_passive_car_carries_a_load_on_its_springs(plant) -> None:
    sb = st.state_feedback_static(plant.car, np.zeros((2, 12)))
    for r in sb.loads:
        np.testing.assert_allclose(r.travel, r.passive_travel, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(r.force, 0.0, atol=1e-12)
    seat2 = sb.load("passenger_seat2")
    # the rear suspension carries most of a rear passenger: it compresses (travel < 0)
    assert seat2.passive_travel[1] < seat2.passive_travel[0] < 0
    # total weight is carried by the tyres: sum of the tyre forces equals the weight
    q = np.linalg.solve(plant.car.K, StaticLoad("w", 75.0, "seat2").generalised_force(
        plant.car.params))
    p = plant.car.params
    assert p.k_t1 * q[4] + p.k_t2 * q[5] == pytest.approx(-75.0 * 9.80665, rel=1e-12)


@pytest.mark.parametrize("weights", ["table5", "other"])
def test_state_feedback_static_equals_the_closed_loop_steady_state(plant, weights) -> None:
    w = plant.scenario.weights if weights == "table5" else replace(
        plant.scenario.weights, xp2=100.0, f2=0.5)
    d = make_design(plant, "adm", w)
    car = plant.car
    sb = st.state_feedback_static(car, d.K)
    travel_rows = np.zeros((2, 12))
    travel_rows[0, [0, 1, 4]] = [1, car.params.b1, -1]
    travel_rows[1, [0, 1, 5]] = [1, -car.params.b2, -1]
    for r in sb.loads:
        x = -np.linalg.solve(car.A - car.B @ d.K, _load_input(car, r.load.generalised_force(
            car.params)))
        np.testing.assert_allclose(r.travel, travel_rows @ x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(r.force, -d.K @ x, rtol=1e-9, atol=1e-9)
        assert np.allclose(x[6:], 0.0, atol=1e-12)  # at rest
    # Table 5's state feedback on a rear passenger (issue 28: 2.2 / -3.7 kN)
    if weights == "table5":
        np.testing.assert_allclose(sb.load("passenger_seat2").force, [2223.0, -3685.0],
                                   rtol=2e-3)


def test_lqg_static_equals_the_sampled_loop_steady_state(lqg) -> None:
    plant, sp, ctrl = lqg
    car = plant.car
    K0 = st.controller_dc_gain(ctrl.A, ctrl.B, ctrl.apply_row,
                               np.zeros((2, sp.Cy.shape[0])))
    sb = st.lqg_static(car, sp.meas.names, K0)
    nz, nu = sp.Gam.shape
    nc = ctrl.A.shape[0]
    # the continuous truth model's load input: the plant's velocity rows, zero elsewhere
    for r in (*sb.loads, *sb.offsets):
        b = np.zeros(nz)
        dy = np.zeros(sp.Cy.shape[0])  # what the sensors read of it beyond their model
        if isinstance(r, st.LoadResponse):
            b[:12] = _load_input(car, r.load.generalised_force(car.params))
            # an accelerometer reads the load's acceleration too (c . M^-1 F)
            for i, name in enumerate(sp.meas.names):
                if SENSORS[name].quantity == "acceleration":
                    c = np.array(sensor_coefficients(name, car.params))
                    dy[i] = c @ b[6:12]
        else:
            dy[sp.meas.names.index(r.sensor)] = r.offset.value
        # b is a constant acceleration input: its ZOH over a sample, through the truth model
        Gb = _zoh_of_constant(sp, b)
        Ap = np.zeros((nz + nu, nz + nu))
        Ap[:nz, :nz] = sp.Phi
        Bp = np.vstack([sp.Gam, np.eye(nu)])
        Cp = np.hstack([sp.Cy, sp.Dy])
        Acl = np.block([[Ap, Bp @ ctrl.apply_row], [ctrl.B @ Cp, ctrl.A]])
        rhs = np.r_[Gb, np.zeros(nu), ctrl.B @ dy]
        zeta = np.linalg.solve(np.eye(nz + nu + nc) - Acl, rhs)
        force = ctrl.apply_row @ zeta[nz + nu:]
        travel = np.array([sp.out[i] @ zeta[:nz] for i in _travel_out_rows()])
        np.testing.assert_allclose(r.force, force, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(r.travel, travel, rtol=1e-6, atol=1e-10)
    # Table 5's LQG: its DC gain on travel all but cancels the springs (issue 28)
    seat2 = sb.load("passenger_seat2")
    assert abs(seat2.ratio[1]) > 100
    assert 1e3 < max(abs(o.force).max() for o in sb.offsets if o.sensor == "travel2") < 1e4


def _travel_out_rows() -> list[int]:
    return [VARIABLES.index("travel1"), VARIABLES.index("travel2")]


def _zoh_of_constant(sp, b):
    """The state a constant input ``b`` adds over one sample, through the continuous truth
    model the sampled plant was built from."""
    F, *_ = _continuous_truth(sp.plant, sp.actuator_bandwidth, sp.wk)
    _, G = zoh(F, b[:, None], sp.sample_time)
    return G[:, 0]


def test_load_cases_are_the_issue_s() -> None:
    names = {c.name: c for c in LOAD_CASES}
    assert names["passenger_seat1"].mass == names["passenger_seat2"].mass == 75.0
    assert names["luggage_rear"].mass == 100.0
