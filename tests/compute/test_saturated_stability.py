"""Stability with the actuators saturated (``max_saturated_time_constant``): a saturation's
describing gain is a real number in (0, 1], so a loop that some pair of such gains
destabilises can settle into a limit cycle against the actuators' limits.

The stored gain (tests/data/limit_cycle_gain.json) is trial 100 of a 200-trial run of
``paper`` holding the whole recommended set before this limit existed: it met every linear
limit and its time-domain check settled into a limit cycle after a 5 cm road step. On that
main every linear constraint of the design held: nothing the search measures told it from a
design that settles (the search found it feasible, the verification then failed it).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.nonlinear import Nonlinearities, simulate_nonlinear
from halfcar_tune.compute.robustness import (
    SATURATED_GAINS,
    STATE_SATURATED_GAINS,
    _saturated_split_loop,
    _split_loop,
    lqg_saturated_cases,
    robustness_constraints,
    saturated_cases,
    state_feedback_robustness,
    state_saturated_cases,
)
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.model.events import RoadEvent, event_profile
from halfcar_tune.model.robustness import RECOMMENDED
from halfcar_tune.study.problem import objectives

DATA = Path(__file__).parents[1] / "data"


@pytest.fixture(scope="module")
def whole_set() -> object:
    """``paper`` holding the whole recommended set."""
    base = prepare("paper")
    return prepare(replace(base.scenario, robustness=RECOMMENDED))


def _stored() -> np.ndarray:
    return np.asarray(json.loads((DATA / "limit_cycle_gain.json").read_text())["K"])


def _step(plant: object, K: np.ndarray, switches: Nonlinearities) -> np.ndarray:
    """Both actuators' forces [N] (2, N) over the last 5 s of 30 s after a 5 cm road step."""
    car = plant.car  # type: ignore[attr-defined]
    prof = event_profile(RoadEvent(kind="step", height=0.05, length=0.0),
                         wheelbase=car.params.b1 + car.params.b2, speed=20.0, dt=5e-4,
                         tail=30.0)
    r = simulate_nonlinear(plant, K, prof, switches=switches)  # type: ignore[arg-type]
    late = r.t > r.t[-1] - 5.0
    return np.vstack([r.outputs["f1"][late], r.outputs["f2"][late]])


def test_the_grid_is_every_pair_of_quarters_but_the_nominal_and_the_passive_car() -> None:
    pairs = {g for _, g in SATURATED_GAINS}
    assert len(pairs) == 23 and (1.0, 1.0) not in pairs and (0.0, 0.0) not in pairs
    assert (0.0, 1.0) in pairs and (0.25, 0.75) in pairs
    dense = saturated_cases(21)
    assert len(dense) == 21 * 21 - 2 and pairs <= {g for _, g in dense}


def test_a_gain_that_limit_cycles_is_unstable_with_the_front_actuator_saturated(
        whole_set: object) -> None:
    """The stored design meets the linear limits (disk margin 0.67, stable at 0.7 and 1.4)
    but grows at 1.76 1/s with the front actuator delivering nothing and the rear all; the
    time-domain simulation with the 500 N clip swings +-500 N 25 s after the step, and
    without the clip (the linear loop) comes to rest: the saturation makes the cycle."""
    K = _stored()
    m = state_feedback_robustness(whole_set.car, K)  # type: ignore[attr-defined]
    assert m.disk_margin.alpha >= 0.67 * (1 - 1e-3) and m.stable_gain_range
    worst = min(m.saturated, key=lambda c: c.decay)
    assert worst.gains == (0.0, 1.0) and not worst.stable
    assert -worst.decay == pytest.approx(1.76, abs=0.01)
    assert math.isinf(m.saturated_time_constant)
    assert robustness_constraints(m, RECOMMENDED)["saturated_stability"] > 1
    # the eigenvalues by another route: the closed loop assembled as x' = (A - B N K) x
    car = whole_set.car  # type: ignore[attr-defined]
    lam = np.linalg.eigvals(car.A - car.B[:, 1:] @ K[1:])
    assert lam.real.max() == pytest.approx(-worst.decay, rel=1e-9)
    clipped = _step(whole_set, K, Nonlinearities(lag=False, lift_off=False, stops=False))
    assert np.abs(clipped).max(axis=1).min() >= 499.0  # both still at the clip
    assert (clipped.max(axis=1) - clipped.min(axis=1)).max() >= 900.0  # and swinging
    linear = _step(whole_set, K, Nonlinearities.none())
    assert (linear.max(axis=1) - linear.min(axis=1)).max() < 1.0  # at rest, the same road


def test_a_gain_stable_in_every_saturated_case_comes_to_rest_at_the_clip(
        whole_set: object) -> None:
    """The gain solve from the same start under the limit (the design of
    tests/data/saturated_stable_gain.json, comfort 0.2245): every saturated pair of the
    verification's 21 x 21 grid stable, and after the 5 cm step the clipped forces come to
    rest within 0.5 N over the last 5 s."""
    data = json.loads((DATA / "saturated_stable_gain.json").read_text())
    K = np.asarray(data["K"])
    car = whole_set.car  # type: ignore[attr-defined]
    m = state_feedback_robustness(car, K)
    assert m.saturated_time_constant <= 10.0
    assert robustness_constraints(m, RECOMMENDED)["saturated_stability"] <= 0
    for _, g in saturated_cases(21):
        assert np.linalg.eigvals(car.A - car.B @ np.diag(g) @ K).real.max() < 0, g
    f = _step(whole_set, K, Nonlinearities(lag=False, lift_off=False, stops=False))
    assert (f.max(axis=1) - f.min(axis=1)).max() < 0.5


def test_the_lqg_saturated_loop_is_the_law_fed_the_force_delivered() -> None:
    """The sampled controller's saturated loop (the stored LQG gain design of
    ``paper-sensors``): at full delivery the nominal loop; at fractions ``(a, b)``, the
    loop assembled from the law that runs on the car (``x+ = A0 x + B0 y + G N v``: the
    estimator fed the force delivered), whose delayed command reads its buffer."""
    data = json.loads((DATA / "lqg_gain_design.json").read_text())
    plant = prepare("paper-sensors")
    sp = objectives.sampled_plant(plant, False)
    ctrl = objectives.lqg_controller(plant, "adm", GainSpec.from_record(data), sp)
    assert np.array_equal(_saturated_split_loop(sp, ctrl, (1.0, 1.0)),
                          _split_loop(sp, ctrl, (1.0, 1.0)))
    from halfcar_tune.compute.controller_law import law_of

    law = law_of(ctrl, (500.0, 500.0))
    assert sp.delay_samples > 0
    N = np.diag((0.25, 1.0))
    # the controller of the saturated law: A0 + G N C, B0 + G N D
    shed = replace(ctrl, A=law.A0 + law.G @ N @ law.C, B=law.B0 + law.G @ N @ law.D)
    expected = _split_loop(sp, shed, (1.0, 1.0))
    got = _saturated_split_loop(sp, ctrl, (0.25, 1.0))
    assert np.allclose(got, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    cases = lqg_saturated_cases(sp, ctrl)
    assert len(cases) == len(SATURATED_GAINS) and all(c.stable for c in cases)
    # the design the run offers: slowest 8.1 s, with the front actuator delivering nothing
    slow = min(cases, key=lambda c: c.decay)
    assert slow.gains == (0.0, 1.0) and 1 / slow.decay == pytest.approx(8.14, abs=0.05)


def test_a_controller_without_the_law_s_command_input_fails_the_limit() -> None:
    """Without ``G`` (no anti-windup law to build the saturated loop from) no case is
    computed: the limit fails, and the verdict says why, rather than vanishing."""
    from halfcar_tune.study.verification.robust_verdict import robustness_reasons

    data = json.loads((DATA / "lqg_gain_design.json").read_text())
    plant = prepare("paper-sensors")
    sp = objectives.sampled_plant(plant, False)
    ctrl = objectives.lqg_controller(plant, "adm", GainSpec.from_record(data), sp)
    bare = replace(ctrl, command_input=np.zeros((0, 2)))
    assert lqg_saturated_cases(sp, bare) == ()
    from halfcar_tune.compute.robustness import lqg_robustness

    m = lqg_robustness(sp, bare, points=40)
    assert robustness_constraints(m, RECOMMENDED)["saturated_stability"] == 1.0
    assert any("cannot be checked" in r for r in robustness_reasons(m, RECOMMENDED))


def test_the_verification_checks_the_schedule_s_other_speeds_too() -> None:
    """The controllers of the other table speeds (15-25 m/s but 20), each on its own speed's
    sampled plant: 10 x 23 saturated cases, every one stable for the offered design, its
    slowest as slow as the nominal's to 5 % (measured 8.1 s at 20 m/s)."""
    from halfcar_tune.study.verification.verify import _scheduled_saturated_cases

    data = json.loads((DATA / "lqg_gain_design.json").read_text())
    plant = prepare("paper-sensors")
    sp = objectives.sampled_plant(plant, False)
    spec = GainSpec.from_record(data)
    cases = _scheduled_saturated_cases(plant, sp, objectives.speed_schedule(plant, "adm", spec))
    assert len(cases) == 10 * len(SATURATED_GAINS)
    assert {c.name.split(",")[0] for c in cases} == {f"at {v} m/s" for v in range(15, 26)
                                                     if v != 20}
    assert all(c.stable for c in cases)
    assert 1 / min(c.decay for c in cases) == pytest.approx(8.14, rel=0.05)


def test_a_state_feedback_unstable_between_the_quarters_fails_the_search_s_limit() -> None:
    """The screened gain task's design of a run whose search held the saturated cases on
    quarters (tests/data/quarter_gap_gain.json, comfort 0.16095 on ``paper``): stable on
    every quarter pair, so the search took it, and unstable on the verification's finer grid
    (19 of 439 pairs near f1 x0.1, f2 x0.15), so the verification refused it. The search's
    grid of a state feedback is tenths: its limit sees the instability too."""
    plant = prepare("paper")
    spec = GainSpec.from_record(json.loads((DATA / "quarter_gap_gain.json").read_text()))
    bw = plant.scenario.actuator.bandwidth
    quarters = state_saturated_cases(plant.car, spec.K, bw, SATURATED_GAINS)
    assert all(c.stable for c in quarters)
    dense = [c for c in state_saturated_cases(plant.car, spec.K, bw, saturated_cases(21))
             if not c.stable]
    assert len(dense) == 19
    worst = min(dense, key=lambda c: c.decay)
    assert worst.gains == pytest.approx((0.1, 0.15))
    assert -worst.decay == pytest.approx(0.127, abs=5e-4)
    m = objectives.measure(plant, "adm", spec)
    assert m.constraints["saturated_stability"] > 0 and not m.feasible
    assert {g for _, g in STATE_SATURATED_GAINS} >= {(0.1, 0.1), (0.1, 0.2), (0.2, 0.1)}
    assert len(STATE_SATURATED_GAINS) == 11 * 11 - 2
