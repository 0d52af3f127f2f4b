"""The gain refinement: its exact Jacobian along gain directions against central differences,
and its solve on ``paper``, checked by a second method (the frequency-domain x90) and by a
dense-grid disk margin."""

from __future__ import annotations

import numpy as np
import pytest

from halfcar_tune.compute import margins as mg
from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.independent_x90 import exact_delay_x90
from halfcar_tune.compute.weighting import GainSpec, gain_design
from halfcar_tune.study.engine.gain_refine import STATE_ROUNDS, run_gain_task
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.problem.gain_solve import RESTART_GAIN, plant_solver, solve_gain
from halfcar_tune.study.problem.robustness_terms import is_robust_constraint


@pytest.mark.parametrize("seed", [0, 3])
def test_gain_jacobian_matches_central_differences(plant, seed: int) -> None:
    """Every part and every constraint but the robustness ones (forward differences by
    construction, screened to zero far from their limits) along four random directions."""
    d0 = objectives.design(plant, "adm", plant.scenario.weights)
    rng = np.random.default_rng(seed)
    K = d0.K * (1 + 0.05 * rng.uniform(-1, 1, d0.K.shape))
    dirs = rng.normal(size=(4, 2, 12)) * np.abs(d0.K)
    d = gain_design(plant.car, K, d0.problem.R)
    s = objectives.measure_gain_sensitivity(plant, d, dirs)
    h = 1e-5
    for j in range(dirs.shape[0]):
        up = objectives.measure_design(plant, gain_design(plant.car, K + h * dirs[j], d0.problem.R))
        dn = objectives.measure_design(plant, gain_design(plant.car, K - h * dirs[j], d0.problem.R))
        for k in objectives.OBJECTIVES:
            fd = (np.array(up.parts[k]) - np.array(dn.parts[k])) / (2 * h)
            np.testing.assert_allclose(s.parts_jacobian[k][:, j], fd, rtol=1e-4,
                                       atol=1e-6 * np.abs(fd).max())
        names = list(s.constraints)
        assert names == list(up.constraints)
        for i, name in enumerate(names):
            if is_robust_constraint(name):
                continue
            fd_c = (up.constraints[name] - dn.constraints[name]) / (2 * h)
            assert s.constraints_jacobian[i, j] == pytest.approx(fd_c, rel=1e-4, abs=1e-6), name


def test_gain_solve_beats_the_weights_and_meets_every_limit(plant) -> None:
    """From Table 5's ADM design (comfort 0.461): the gain solve under every limit of
    ``paper`` (Table 3, the x90 caps, damping, step and noise force, saturation, disk margin
    0.67, slowest mode 4 s) ends below 0.6 x its start, feasible; the comfort it reports
    agrees with the exact-delay frequency-domain x90 (no Pade) to 1 %, and the disk margin
    with a dense frequency grid."""
    w = plant.scenario.weights
    d0 = objectives.design(plant, "adm", w)
    r = solve_gain(d0.K, d0.problem.R, *plant_solver(plant, "raw"))
    assert r.K is not None
    assert r.value < 0.6 * r.start_value
    m = objectives.measure(plant, "adm", GainSpec(r.K, d0.problem.R))
    assert m.feasible and m.comfort == pytest.approx(r.value, rel=1e-12)
    x90 = dict(zip(VARIABLES, exact_delay_x90(plant.car, plant.scenario.road, r.K), strict=True))
    lim = plant.scenario.limits
    comfort = max(x90["xp1_acc"] / lim.xp1_acc, x90["xp2_acc"] / lim.xp2_acc)
    assert comfort == pytest.approx(m.comfort, rel=1e-2)
    loop = mg.state_feedback_loop(plant.car.A, plant.car.B, r.K)
    dense = mg._balanced_inverse_mu(loop(np.geomspace(1e-3, 1e3, 200_000))).min()
    assert dense >= plant.scenario.robustness.min_disk_margin * (1 - 1e-6)
    # the task of the search: the same solve, then a second round from its gain (the first
    # improved by far more than RESTART_GAIN), no worse, feasible, its margin on the grid
    spec, evaluations = run_gain_task(plant, "adm", "raw",
                                      {f"w_{n}": v for n, v in w.as_dict().items()})
    assert STATE_ROUNDS == 2 and r.value < r.start_value * (1 - RESTART_GAIN)
    assert spec is not None and evaluations > r.evaluations
    m2 = objectives.measure(plant, "adm", spec)
    assert m2.feasible and m2.comfort <= r.value
    loop2 = mg.state_feedback_loop(plant.car.A, plant.car.B, spec.K)
    dense2 = mg._balanced_inverse_mu(loop2(np.geomspace(1e-3, 1e3, 200_000))).min()
    assert dense2 >= plant.scenario.robustness.min_disk_margin * (1 - 1e-6)
