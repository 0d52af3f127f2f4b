"""Time-domain verification of sampled LQG controllers, and of an LQG study's front."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.lqg import lqg_design
from halfcar_tune.compute.lqg_statistics import evaluate_lqg
from halfcar_tune.model.events import RoadEvent
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.objectives import lqg_problem, sampled_plant
from halfcar_tune.study.tables.results import trials_frame
from halfcar_tune.study.verification.front import FRONT_SETTINGS, VERIFY_PREFIX
from halfcar_tune.study.verification.verify import verify_controller

SCENARIO = "paper-sensors"


def test_table5_lqg_rings_after_a_road_step() -> None:
    """Table 5's weights as the plain LQG controller of paper-sensors: the random road is
    within every limit, but after a 5 cm step the force swings for 25 s (30 s without the
    anti-windup), the slow mode of the estimated absolute heights (7.98 s). A 10 s tail
    misreads it (a limit cycle without the anti-windup, a settling within 8 s with it); the
    default tail (five time constants) sees it settle, and the verdict fails the design for
    what it is: a mode slower than the scenario's 4 s, instability at 1.4 x actuator gain.
    The linear x90 it compares against are the sampled loop's exact ones."""
    plant = prepare(SCENARIO)
    sp = sampled_plant(plant)
    ctrl = lqg_design(sp, lqg_problem(plant, "adm", plant.scenario.weights))
    settings = replace(FRONT_SETTINGS, events=(RoadEvent("step"),))
    v = verify_controller(plant, ctrl, sp, rng=np.random.default_rng(0), settings=settings)
    exact = evaluate_lqg(sp, ctrl).x90
    assert v.linear_x90["xp1_acc"] == pytest.approx(exact["xp1_acc"], rel=1e-12)
    assert not v.passes
    assert any(r.startswith("robustness: the slowest mode's time constant 7.98 s exceeds the "
                            "limit 4 s") for r in v.reasons), v.reasons
    assert any(r.startswith("tolerances: unstable on the car with actuator gain 1.4 / 1.4")
               for r in v.reasons)
    assert not any(r.startswith(("xp1_acc", "f1:", "f2:")) for r in v.reasons)
    step = v.events[0]
    assert not step.limit_cycle and step.settling_time is not None
    assert step.settling_time > 20.0  # s: 24.5 measured (30.3 without the anti-windup)
    short = verify_controller(plant, ctrl, sp, rng=np.random.default_rng(0),
                              settings=replace(settings, event_tail=10.0))
    s10 = short.events[0]  # what a 10 s tail calls it
    assert s10.limit_cycle or s10.settling_time < 0.5 * step.settling_time
    # the seat accelerations on the random road: simulated within 25 % of the exact x90
    # (four 30 s roads)
    assert v.simulated_x90["xp1_acc"] == pytest.approx(exact["xp1_acc"], rel=0.25)


@pytest.mark.slow
def test_an_lqg_study_verifies_its_front(tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """An LQG run verifies its front as the controllers run on the car: a verdict per
    verified trial, and the tables count a failed one as not feasible."""
    monkeypatch.delenv("HALFCAR_NO_VERIFY", raising=False)  # the real time-domain check
    r = tune(trials=24, scenario=SCENARIO, refine=False,
             storage=f"sqlite:///{tmp_path / 's.db'}")
    assert r.verification is not None and r.verification.verified >= 1
    verdicts = {k: v for k, v in r.study.user_attrs.items() if k.startswith(VERIFY_PREFIX)}
    assert len(verdicts) == r.verification.verified
    frame = trials_frame(r.study)
    verified = frame[frame["verified"] != ""]
    assert len(verified) == r.verification.verified
    assert not frame.loc[frame["verified"] == "fail", "feasible"].any()
