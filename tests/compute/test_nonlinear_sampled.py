"""The sampled LQG controller simulated on the car: against the exact statistics of its
linear loop, the clip, the delay, the road's resampling, and its verification."""

from __future__ import annotations

import math

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.lqg import lqg_design
from halfcar_tune.compute.lqg_statistics import evaluate_lqg
from halfcar_tune.compute.nonlinear import Nonlinearities, hardware_of
from halfcar_tune.compute.nonlinear_sampled import sample_steps, simulate_sampled
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.events import RoadEvent, event_profile
from halfcar_tune.model.road import RoadProfile, generate_profile, resample_profile
from halfcar_tune.study.problem.objectives import lqg_problem, sampled_plant

SCENARIO = "paper-sensors"


@pytest.fixture(scope="module")
def loop():
    plant = prepare(SCENARIO)
    sp = sampled_plant(plant)
    ctrl = lqg_design(sp, lqg_problem(plant, "adm", plant.scenario.weights))
    return plant, sp, ctrl


def _road(plant, sp, rng, duration: float) -> RoadProfile:
    T = sp.sample_time
    fine = generate_profile(plant.scenario.road, wheelbase=plant.car.params.wheelbase,
                            duration=duration, dt=T / 16, rng=rng)
    return resample_profile(fine, T / 4)


@pytest.mark.parametrize("seed", [0, 1])
def test_linear_sampled_loop_matches_its_exact_statistics(loop, seed) -> None:
    """Everything nonlinear off, the sensors' noise on: the simulated x90 at the sample
    instants agree with the discrete Lyapunov equation's within 3 standard errors of the
    mean over 6 roads plus 1.5 % (the road is linear between samples 0.5 ms apart, the
    evaluation's a continuous process: the tyre deflection reads that as 0.8 % less)."""
    plant, sp, ctrl = loop
    exact = evaluate_lqg(sp, ctrl).x90
    rng = np.random.default_rng(seed)
    runs = []
    for _ in range(6):
        r = simulate_sampled(plant, ctrl, sp, _road(plant, sp, rng, 130.0), rng=rng,
                             switches=Nonlinearities.none(), settle=10.0, record_every=4)
        assert not r.diverged
        runs.append(r.x90())
    for v in ("x", "theta", "xp1_acc", "xp2_acc", "f1", "f2", "tyre1", "tyre2", "travel1",
              "travel2"):
        values = np.array([x[v] for x in runs])
        se = values.std(ddof=1) / math.sqrt(values.size)
        assert abs(values.mean() - exact[v]) <= 3 * se + 0.015 * exact[v], v


def test_the_clip_holds_and_is_counted(loop) -> None:
    """With 60 N actuators the exerted force never exceeds 60 N, the command does, and the
    saturated fraction is the share of steps whose command is above the clip."""
    plant, sp, ctrl = loop
    hw = hardware_of(plant)
    tight = type(hw)(max_force=(60.0, 60.0), bandwidth=hw.bandwidth, travel=hw.travel,
                     stop_stiffness=hw.stop_stiffness, static_load=hw.static_load)
    r = simulate_sampled(plant, ctrl, sp, _road(plant, sp, np.random.default_rng(3), 20.0),
                         rng=np.random.default_rng(4), hardware=tight)
    f, cmd = r.outputs["f1"], r.outputs["f1_cmd"]
    assert np.nanmax(np.abs(f)) <= 60.0 + 1e-9
    assert np.nanmax(np.abs(cmd)) > 60.0
    assert r.saturated_fraction[0] == pytest.approx(float(np.mean(np.abs(cmd) > 60.0)),
                                                    abs=2e-3)
    # the command is held over each sample: it changes only every 4 steps
    changes = np.flatnonzero(np.diff(cmd) != 0) + 1
    assert changes.size and np.all(changes % 4 == 0)


def test_the_delay_moves_the_first_command_by_one_sample(loop) -> None:
    """After a step under the front wheel, from rest and without noise, the command first
    departs from zero one sample after the sensors first see the step (one sample of
    delay)."""
    plant, sp, ctrl = loop
    prof = event_profile(RoadEvent("step"), wheelbase=plant.car.params.wheelbase, speed=20.0,
                         dt=sp.sample_time / 16, lead=0.1, tail=2.0)
    prof = resample_profile(prof, sp.sample_time / 4)
    r = simulate_sampled(plant, ctrl, sp, prof, rng=np.random.default_rng(0), noise=False)
    cmd = r.outputs["f1_cmd"]
    first = int(np.flatnonzero(np.abs(cmd) > 0)[0])
    hit = int(np.flatnonzero(prof.y1 > 0)[0])  # the step reaches the tyre
    sample_after_hit = math.ceil(hit / 4) * 4  # the sensors read it at this step
    assert first == sample_after_hit + 4


def test_a_road_on_another_grid_is_refused(loop) -> None:
    plant, sp, ctrl = loop
    road = generate_profile(plant.scenario.road, wheelbase=plant.car.params.wheelbase,
                            duration=1.0, dt=3e-4, rng=np.random.default_rng(0))
    with pytest.raises(ParameterError, match="does not divide the sample time"):
        simulate_sampled(plant, ctrl, sp, road, rng=np.random.default_rng(0))
    assert sample_steps(2e-3, 5e-4) == 4


def test_resample_profile_is_exact_for_a_linear_road() -> None:
    t = np.arange(0, 1.0 + 1e-12, 1e-3)
    prof = RoadProfile(t=t, y1=0.3 * t, y2=0.3 * np.maximum(t - 0.1, 0), dt=1e-3,
                       delay_steps=100, speed=20.0)
    r = resample_profile(prof, 2.5e-4)
    assert r.dt == 2.5e-4 and r.delay_steps == 400
    np.testing.assert_allclose(r.y1, 0.3 * r.t, atol=1e-15)
    np.testing.assert_allclose(r.y2, 0.3 * np.maximum(r.t - 0.1, 0), atol=1e-12)
    with pytest.raises(ParameterError):
        resample_profile(prof, 0.0)


def test_a_controller_simulated_with_another_actuator_is_refused(loop) -> None:
    """The controller of an ideal actuator on a car with a 15 Hz lag (or the reverse, with
    the lag switched off) would be a silent mismatch: one clear error instead."""
    plant, sp, ctrl = loop
    hw = hardware_of(plant)
    lagged = type(hw)(max_force=hw.max_force, bandwidth=15.0, travel=hw.travel,
                      stop_stiffness=hw.stop_stiffness, static_load=hw.static_load)
    road = _road(plant, sp, np.random.default_rng(0), 1.0)
    with pytest.raises(ParameterError, match="designed for an ideal actuator, the simulated "
                                             "car has a 15 Hz lag"):
        simulate_sampled(plant, ctrl, sp, road, rng=np.random.default_rng(0), hardware=lagged)
