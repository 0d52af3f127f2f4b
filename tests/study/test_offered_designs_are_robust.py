"""Issue 28, done when: every design a run offers as passing on ``paper-sensors`` holds its
margins when checked by code independent of the search: the time-domain simulator
(``compute/nonlinear_sampled.py``, the continuous car integrated between samples, the
controller stepped as on the ECU) runs the offered controller on a car whose actuators
deliver 0.51 and 1.99 x the force commanded, both at once: the disk margin of 0.67 the
search holds guarantees every gain in [0.498, 2.008] simultaneously, so each loop must come
to rest after a road step. The plain LQG controller of Table 5 (disk margin 0.002) is shown
to diverge there, so the check can fail."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.lqg import lqg_design
from halfcar_tune.compute.nonlinear import DEFAULT_DT, Nonlinearities
from halfcar_tune.compute.nonlinear_sampled import simulate_sampled
from halfcar_tune.compute.tolerance import ModelDraw, draw_plant
from halfcar_tune.model.events import RoadEvent, event_profile
from halfcar_tune.model.road import resample_profile
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.objectives import lqg_controller, lqg_problem, sampled_plant
from halfcar_tune.study.tables.results import pareto_frame, trials_frame

pytestmark = pytest.mark.slow

GAINS = (0.51, 1.99)
"""Inside the range a disk margin of 0.67 guarantees, near its ends."""


def _step_response(plant, ctrl, sp, gain: float):
    """The linear loop (no clip, lift-off or stops) of ``ctrl`` on the car whose actuators
    deliver ``gain`` x the command, over a 5 cm road step and 25 s after it."""
    car = draw_plant(plant, ModelDraw(f"g{gain}", (gain, gain)))
    T = ctrl.sample_time
    step = T / max(1, math.ceil(T / DEFAULT_DT - 1e-9))
    prof = resample_profile(event_profile(RoadEvent("step"), wheelbase=plant.car.params.wheelbase,
                                          speed=plant.scenario.road.speed, dt=step / 4,
                                          tail=25.0), step)
    return simulate_sampled(car, ctrl, sp, prof, rng=np.random.default_rng(0),
                            switches=Nonlinearities.none(), noise=False)


def _settles(r) -> bool:
    if r.diverged:
        return False
    f = np.abs(np.stack([r.outputs["f1"], r.outputs["f2"]]))
    if not np.isfinite(f).all():
        return False
    last = r.t >= r.t[-1] - 2.0
    return bool(f[:, last].max() < 0.02 * f.max())


def test_the_offered_lqg_designs_keep_their_gain_margin(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HALFCAR_NO_VERIFY", raising=False)
    r = tune(trials=24, scenario="paper-sensors", refine=False,
             storage=f"sqlite:///{tmp_path / 's.db'}")
    front = pareto_frame(trials_frame(r.study))
    offered = front[front["verified"] == "pass"]
    assert len(offered) >= 1, front[["number", "verified"]]
    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    for _, row in offered.iterrows():
        w = Weights(**{n: float(row[f"w_{n}"]) for n in TABLE3_VARIABLES})
        assert row["disk_margin"] >= 0.67 - 1e-9
        ctrl = lqg_controller(plant, "adm", w, sp)
        for g in GAINS:
            assert _settles(_step_response(plant, ctrl, sp, g)), (int(row["number"]), g)


def test_the_check_fails_the_plain_lqg_controller() -> None:
    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    plain = lqg_design(sp, lqg_problem(plant, "adm", plant.scenario.weights))
    assert not _settles(_step_response(plant, plain, sp, 1.99))
