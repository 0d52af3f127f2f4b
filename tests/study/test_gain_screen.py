"""The screened gain solve (random weight starts of the central box, the first stage of each,
the whole solve from the two lowest) on ``paper`` with every recommended ``[robustness]``
limit on, the static-load and offset limits that no ten weights meet among them: the design
it ends with is checked by code independent of the search (the static loads and offsets
from the closed loop's state-space steady state, the disk margin on a dense grid)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute import margins as mg
from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.study.engine.gain_refine import (
    SCREEN_DECADES,
    run_screened_gain_task,
    screen_weights,
)
from halfcar_tune.study.problem import objectives
from tests.helpers import paper_recommended_file

TARGET = 0.183
"""Issue 29's target under the static-load limits (an independent search found 0.1739);
measured: 0.17608, 0.17563 and 0.17785 for seeds 0, 1 and 2."""


def test_random_starts_lie_in_the_central_box_and_the_search_box() -> None:
    rng = np.random.default_rng(3)
    logs = np.log10([list(w.values()) for w in screen_weights(rng, 200)])
    assert logs.min() >= -SCREEN_DECADES and logs.max() <= SCREEN_DECADES
    assert logs.min() < -0.9 * SCREEN_DECADES and logs.max() > 0.9 * SCREEN_DECADES
    box = {f"w_{n}": (0.5, 4.0) for n in ("x", "f1")}
    narrow = np.array([[w["w_x"], w["w_f1"], w["w_theta"]]
                       for w in screen_weights(rng, 50, box=box)])
    assert narrow[:, :2].min() >= 0.5 and narrow[:, :2].max() <= 4.0
    assert narrow[:, 2].min() < 0.1  # the others keep the central box
    # the same seed, the same starts (every worker and every resume of a study)
    assert screen_weights(np.random.default_rng(7)) == screen_weights(np.random.default_rng(7))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_screened_solve_carries_a_passenger_at_the_issues_comfort(tmp_path: Path,
                                                                   seed: int) -> None:
    plant = prepare(str(paper_recommended_file(tmp_path)))
    starts = screen_weights(np.random.default_rng(seed))
    k, spec, evaluations = run_screened_gain_task(plant, "adm", "raw", starts)
    assert spec is not None and 0 <= k < len(starts) and evaluations > 0
    m = objectives.measure(plant, "adm", spec)
    assert m.feasible and m.comfort <= TARGET
    car, K = plant.car, spec.K
    Acl = car.A - car.B @ K
    assert np.linalg.eigvals(Acl).real.max() < 0
    travel = np.zeros((2, 12))
    travel[:, :6] = [[1.0, car.params.b1, 0, 0, -1.0, 0], [1.0, -car.params.b2, 0, 0, 0, -1.0]]
    minv = 1.0 / np.diag(car.M)
    rob = plant.scenario.robustness
    for seat in (2, 3):  # a 75 kg passenger on the driver's and on the rear seat
        e = np.zeros(12)
        e[6 + seat] = -75.0 * 9.80665 * minv[seat]
        x_active, x_passive = -np.linalg.solve(Acl, e), -np.linalg.solve(car.A, e)
        ratio = (travel @ x_active) / (travel @ x_passive)
        assert np.all(ratio >= -1e-9) and np.all(ratio <= rob.load_travel_ratio + 1e-6), ratio
        assert np.abs(K @ x_active).max() <= rob.load_force * (1 + 1e-6)
    wheelbase = car.params.b1 + car.params.b2
    for j in range(6):  # 1 mm on each height the gain reads (theta: 1 mm over the wheelbase)
        off = np.zeros(12)
        off[j] = 1e-3 / wheelbase if j == 1 else 1e-3
        x = np.linalg.solve(Acl, car.B @ K @ off)  # 0 = A x - B K (x + off)
        assert np.abs(K @ (x + off)).max() <= rob.offset_force * (1 + 1e-6), j
    loop = mg.state_feedback_loop(car.A, car.B, K)
    dense = mg._balanced_inverse_mu(loop(np.geomspace(1e-3, 1e3, 200_000))).min()
    assert dense >= rob.min_disk_margin * (1 - 1e-6)
