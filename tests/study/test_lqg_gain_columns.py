"""Issue 26 item 19: the LQG study's ``trials.csv`` fills ``min_damping``, ``gain_position``,
``gain_rate``, ``step_force_*`` and ``noise_force_*``, the measures its buildability
constraints are made of. Failed on 0fb6274: all empty. Since issue 28 those are of the loop
that runs (every mode, the filter's included; the loop's static gain on the sensors and its
steady force after the step), the noise force the regulator's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from halfcar_tune.compute.buildable import gain_measures
from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.robustness import lqg_loop_damping
from halfcar_tune.compute.static import controller_dc_gain, lqg_step_force
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.objectives import (
    STEP_FORCE_MARGIN,
    force_limits,
    lqg_controller,
    sampled_plant,
)
from halfcar_tune.study.tables.results import GAIN_COLUMNS, trials_frame


def test_lqg_trials_have_their_gain_columns(tmp_path) -> None:
    r = tune(trials=2, scenario="paper-sensors", refine=False, verify=False,
             storage=f"sqlite:///{tmp_path / 's.db'}")
    frame = trials_frame(r.study)
    done = frame[frame["state"] == "COMPLETE"]
    assert len(done) == 2
    for k in GAIN_COLUMNS:
        assert done[k].map(math.isfinite).all(), k
    plant = prepare("paper-sensors")
    b = plant.scenario.buildable
    t = next(t for t in r.study.trials if t.number == int(done.iloc[0]["number"]))
    row = done.iloc[0]
    w = Weights(**{n: float(row[f"w_{n}"]) for n in TABLE3_VARIABLES})
    sp = sampled_plant(plant)
    ctrl = lqg_controller(plant, "adm", w, sp)  # the scenario's [lqg] structure
    K = np.asarray(ctrl.K[:, :12], dtype=float)
    if ctrl.K.shape[1] > 12:
        K = np.linalg.solve(np.eye(2) + ctrl.K[:, 12:14], K)
    Cc, Dc = (ctrl.apply_row, np.zeros((2, sp.Cy.shape[0]))) if sp.delay_samples else (
        ctrl.C, ctrl.D)
    K0 = controller_dc_gain(ctrl.A, ctrl.B, Cc, Dc)
    travel = [i for i, n in enumerate(sp.meas.names) if n.startswith("travel")]
    others = [i for i in range(len(sp.meas.names)) if i not in travel]
    assert row["gain_position"] == pytest.approx(np.abs(K0[:, travel]).max(), rel=1e-9)
    # the washout leaves the travel stiffness alone on the travel sensors (paper-sensors)
    assert row["gain_position"] == pytest.approx(plant.scenario.lqg.travel_stiffness,
                                                 rel=1e-9)
    assert row["gain_rate"] == pytest.approx(np.abs(K0[:, others]).max(), rel=1e-9)
    assert row["min_damping"] == pytest.approx(float(lqg_loop_damping(sp, ctrl).min()),
                                               rel=1e-9)
    # the stored constraints are made of the same measures
    c = t.constraints
    assert isinstance(c, dict)
    assert row["min_damping"] == pytest.approx(b.min_damping * (1 - c["damping"]), rel=1e-9)
    cap = STEP_FORCE_MARGIN * force_limits(plant)[0]
    assert abs(row["step_force_f1"]) == pytest.approx(
        cap * math.sqrt(c["step_force:f1"] + 1), rel=1e-9, abs=1e-3)
    g = gain_measures(plant.car, K, np.array([-1.0 + 0j]), step_height=b.step_height,
                      position_noise=b.position_noise, rate_noise=b.rate_noise)
    assert row["noise_force_f1"] == pytest.approx(float(g.noise_force[0]), rel=1e-9)
    step = lqg_step_force(plant.car, sp.meas.names, K0, b.step_height)
    assert row["step_force_f2"] == pytest.approx(float(step[1]), abs=1e-6)
