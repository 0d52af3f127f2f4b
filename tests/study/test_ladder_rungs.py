"""Issue 29, done when: each rung of the ladder ``run`` prints, re-evaluated, holds every
limit it claims, and the rungs are in order. On ``paper``: the LMI bound with the x90 caps
(its gain, recomputed with the Lyapunov equation on the evaluation's augmented system, meets
the Table 3 limits and every cap), the direct-gain optimum (its gain, measured as a trial,
meets every limit of the search) and the search's best design (the same)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.lmi import comfort_bound
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.tables.results import best_feasible_designs, trials_frame
from halfcar_tune.study.yardsticks import yardstick
from halfcar_tune.study.yardsticks.direct import direct_gain, measure_gain

pytestmark = pytest.mark.slow


def test_every_rung_holds_the_limits_it_claims(tmp_path: Path) -> None:
    plant = prepare("paper")
    caps = yardstick.scenario_caps(plant.scenario)
    assert set(caps) == {"travel1", "travel2", "tyre1", "tyre2", "f1", "f2"}
    # the bound: Table 3 and the caps, re-evaluated off the SDP's own model
    b = comfort_bound(plant, caps)
    assert b.feasible and b.augmented_gain is not None
    x90 = yardstick._bound_gain_x90(plant, b.augmented_gain)
    assert x90 is not None
    held = {**plant.scenario.limits.as_dict()}
    for v, c in caps.items():
        held[v] = min(c, held.get(v, math.inf))
    for v, cap in held.items():
        if v not in ("xp1_acc", "xp2_acc"):
            assert x90[v] <= cap * (1 + 1e-6), v
    lim = plant.scenario.limits
    reached = max(x90["xp1_acc"] / lim.xp1_acc, x90["xp2_acc"] / lim.xp2_acc)
    assert reached == pytest.approx(b.comfort, rel=1e-3)
    assert yardstick.bound_problem(plant, b, caps=True) == ""
    # the search's best, and the direct rung from it and Table 5: every limit of the search
    study = tune(40, storage=f"sqlite:///{tmp_path / 's.db'}", study_name="l").study
    trials = trials_frame(study)
    starts = best_feasible_designs(trials, 3)
    best = objectives.measure(plant, "adm", starts[0])
    assert best.feasible
    d = direct_gain(plant, starts[:1])  # from the best design (the run uses three more)
    assert d.status == "feasible"
    m = measure_gain(plant, np.array(d.gain))
    assert m is not None and m.feasible
    assert set(m.constraints) == set(best.constraints)  # the same limits, by name
    # in order, each within the bound's stated accuracy
    assert b.comfort <= d.comfort * (1 + 1e-4)
    assert d.comfort <= best.comfort * (1 + 1e-9)
