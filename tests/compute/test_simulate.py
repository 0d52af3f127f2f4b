"""Time-domain simulation against the analytic x90 and the frequency response."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import evaluate_design, make_design
from halfcar_tune.compute.simulate import simulate, simulate_on_profile
from halfcar_tune.model.iso2631 import wk_filter
from halfcar_tune.model.road import RoadProfile


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("method", ["passive", "adm"])
def test_sample_x90_matches_analytic(plant, method: str, seed: int) -> None:
    """1000 s record. Tolerance: 4 standard errors (from 20 batch variances) plus 1 % for
    the first-order hold of the road between 2 ms samples."""
    d = make_design(plant, method)
    analytic = evaluate_design(plant, d).x90
    sim = simulate(plant, d, duration=1000.0, rng=np.random.default_rng(seed))
    sample, se = sim.x90(), sim.x90_standard_error()
    for v in VARIABLES:
        if analytic[v] == 0:
            assert np.all(sim.outputs[v] == 0)
            continue
        tol = 4 * se[v] + 0.01
        assert abs(sample[v] / analytic[v] - 1) < tol, (v, sample[v], analytic[v], tol)


def test_sinusoidal_road_matches_frequency_response(plant) -> None:
    """A deterministic check of the discretisation: steady-state amplitude and phase of
    every response to a sinusoidal road equal the exact frequency response."""
    d = make_design(plant, "adm")
    car, K = plant.car, d.K
    f0 = 1.7  # Hz
    tau = plant.aug.tau
    dt = tau / 150
    t = np.arange(round(12.0 / dt)) * dt
    a = 0.01
    prof = RoadProfile(t=t, y1=a * np.sin(2 * math.pi * f0 * t),
                       y2=a * np.sin(2 * math.pi * f0 * (t - tau)), dt=dt, delay_steps=150,
                       speed=plant.scenario.road.speed)
    sim = simulate_on_profile(plant, d, prof, settle=0.0)
    w = 2 * math.pi * f0
    delay = np.exp(-1j * w * tau)
    Acl = car.A - car.B @ K
    X = np.linalg.solve(1j * w * np.eye(12) - Acl, car.G @ np.array([1, delay, 1j * w,
                                                                      1j * w * delay]))
    acc = car.passenger_acceleration_rows @ X
    wk = wk_filter().frequency_response([f0])[0]
    p = car.params
    H = {"x": X[0], "theta": X[1], "xp1": X[2], "xp2": X[3], "xt1": X[4], "xt2": X[5],
         "xp1_acc": acc[0], "xp2_acc": acc[1], "f1": -(K @ X)[0], "f2": -(K @ X)[1],
         "tyre1": X[4] - 1, "tyre2": X[5] - delay, "travel1": X[0] + p.b1 * X[1] - X[4],
         "travel2": X[0] - p.b2 * X[1] - X[5], "xp1_acc_wk": wk * acc[0],
         "xp2_acc_wk": wk * acc[1]}
    keep = t > 8.0  # transients (slowest: Wk high-pass at 0.4 Hz) have died out
    for v in VARIABLES:
        expected = a * np.imag(H[v] * np.exp(1j * w * t[keep]))
        scale = a * abs(H[v])
        assert_allclose(sim.outputs[v][keep], expected, atol=2e-3 * scale, err_msg=v)


def test_simulation_is_seeded(plant) -> None:
    d = make_design(plant, "cm")
    a = simulate(plant, d, duration=5.0, rng=np.random.default_rng(3), settle=1.0)
    b = simulate(plant, d, duration=5.0, rng=np.random.default_rng(3), settle=1.0)
    c = simulate(plant, d, duration=5.0, rng=np.random.default_rng(4), settle=1.0)
    assert_allclose(a.outputs["x"], b.outputs["x"], rtol=0, atol=0)
    assert not np.allclose(a.outputs["x"], c.outputs["x"])
    df = a.to_pandas()
    assert {"y1", "y2", *VARIABLES} <= set(df.columns)
