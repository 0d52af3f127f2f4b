"""The direct-gain certificate: the gain measure against an independent method, the ladder
LMI bound <= direct optimum <= weight design, stability margin, the cache."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import make_design, prepare
from halfcar_tune.compute.independent_x90 import exact_delay_x90
from halfcar_tune.model.scenario import Weights
from halfcar_tune.study.problem.objectives import measure
from halfcar_tune.study.yardsticks.direct import direct_gain, measure_gain
from halfcar_tune.study.yardsticks.yardstick import cached_direct, direct_certificate
from tests.helpers import cli

# one pytest-xdist worker with tests/compute/test_lmi.py: the session's paper_bound solved once
pytestmark = pytest.mark.xdist_group("paper_bound")


def test_measure_gain_matches_the_weight_design(plant) -> None:
    """The direct rung measures a gain as the search measures a trial: the same objectives,
    and the same constraints by name and value (every limit of the search, issue 29)."""
    d = make_design(plant, "adm")
    m = measure_gain(plant, d.K)
    ref = measure(plant, "adm", Weights())
    assert m is not None
    assert m.comfort == pytest.approx(ref.comfort, rel=1e-12)
    assert m.x90 == pytest.approx(ref.x90, rel=1e-12)
    assert list(m.constraints) == list(ref.constraints)
    for k, v in ref.constraints.items():
        assert m.constraints[k] == pytest.approx(v, rel=1e-9, abs=1e-9), k


def test_an_unstable_gain_is_refused(plant) -> None:
    K = -5.0 * make_design(plant, "adm").K
    assert np.max(np.linalg.eigvals(plant.car.A - plant.car.B @ K).real) > 0
    assert measure_gain(plant, K) is None


@pytest.mark.slow
def test_the_ladder_on_the_default_scenario(plant, paper_bound, tmp_path: Path) -> None:
    """From Table 5 and a refined-looking start the optimum is feasible, stable with the
    margin, below both starts, above the LMI bound (which may also use the road), and its
    x90 is confirmed by the exact-delay covariance to the Pade error (3e-3 on forces)."""
    starts = [Weights(), Weights(x=0.01, xp1=0.1, xp2=10, xt1=0.1, xt2=0.1, f1=0.3, f2=0.3)]
    r = direct_gain(plant, starts)
    assert r.status == "feasible" and r.starts == 2 and r.evaluations > 100
    K = np.array(r.gain)
    # every limit of the search, its slowest mode (4 s) among them
    m = measure_gain(plant, K)
    assert m is not None and m.feasible
    decay = 1 / plant.scenario.robustness.max_time_constant
    assert np.max(np.linalg.eigvals(plant.car.A - plant.car.B @ K).real) <= -decay * (1 - 1e-6)
    lim = plant.scenario.limits.as_dict()
    assert all(r.x90[k] <= v for k, v in lim.items())
    start = min(measure(plant, "adm", w).comfort for w in starts)
    assert r.comfort < 0.9 * start
    bound = paper_bound.comfort  # what bound_json(plant) reports, solved once per session
    assert r.comfort >= bound * (1 - 1e-4)
    exact = dict(zip(VARIABLES, exact_delay_x90(plant.car, plant.scenario.road, K), strict=True))
    acc = max(exact["xp1_acc"] / lim["xp1_acc"], exact["xp2_acc"] / lim["xp2_acc"])
    assert acc == pytest.approx(r.comfort, rel=3e-3)
    # cached, and the cache keeps the better of two results
    cache = tmp_path / "c.json"
    first = direct_certificate(plant, [Weights()], path=cache)
    better = direct_certificate(plant, starts, path=cache)
    assert better.comfort < first.comfort
    assert cached_direct(plant, path=cache) == better
    assert direct_certificate(plant, [Weights()], path=cache) == better
    assert json.loads(cache.read_text())  # plain JSON


def test_direct_command_json(tmp_path: Path) -> None:
    import os

    env = {**os.environ, "HALFCAR_BOUND_CACHE": str(tmp_path / "c.json")}
    r = cli("direct", "--json", env=env)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) == {"scenario", "status", "comfort", "x90", "gain", "spectral_abscissa",
                        "evaluations", "starts", "from_cache", "notes"}
    assert out["from_cache"] is False and out["notes"] == []
    assert out["status"] == "feasible" and np.array(out["gain"]).shape == (2, 12)
    assert out["comfort"] < measure(prepare("paper"), "adm", Weights()).comfort
