"""The convex yardstick: H2 = LQR cross-check and the LMI comfort bound."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

from halfcar_tune.cli import main
from halfcar_tune.compute import h2_crosscheck as h2
from halfcar_tune.compute import lmi
from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import LAMBDA90, covariance_x90, make_design, prepare
from halfcar_tune.errors import SolverError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights, load_scenario
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.tables.results import trials_frame
from halfcar_tune.study.yardsticks.yardstick import bound_json
from tests.conftest import random_weights

# one pytest-xdist worker: the session's paper_bound (with test_direct) and the bound fixture
pytestmark = pytest.mark.xdist_group("paper_bound")


def _designs():
    rng = np.random.default_rng(2024)
    cases = [("cm", None), ("adm", None)]
    cases += [("adm" if i % 2 else "cm", random_weights(rng)) for i in range(5)]
    return cases


@pytest.mark.parametrize(("method", "w"), _designs())
def test_h2_sdp_equals_lqr(plant, method: str, w) -> None:
    d = make_design(plant, method, None if w is None else Weights(**w))
    r = h2.h2_crosscheck(plant, d)
    assert r.status == "optimal"
    assert r.gain_rel_diff < 1e-3
    assert r.cost_rel_diff < 1e-5


@pytest.fixture(scope="module")
def bound(tmp_path_factory: pytest.TempPathFactory, paper_bound: lmi.BoundResult) -> dict:
    cache = tmp_path_factory.mktemp("cache") / "bound.json"
    return {"plant": prepare("paper"),
            "result": paper_bound,  # lmi.comfort_bound(prepare("paper")), solved once
            "json": bound_json(prepare("paper"), path=cache), "cache": cache}


def test_bound_model_is_the_evaluation_model(plant) -> None:
    m = lmi.bound_model(plant)
    d = make_design(plant, "adm")
    K = np.zeros((2, m.A.shape[0]))
    K[:, :12] = -d.K
    full = covariance_x90(plant.aug, d.K)
    # every output of the bound model (Table 3's, then the travel and tyre caps' outputs)
    want = full[[VARIABLES.index(v) for v in lmi.BOUND_OUTPUTS]]
    np.testing.assert_allclose(lmi.bound_model_x90(m, K), want, rtol=1e-6)


@pytest.mark.slow
def test_bound_gain_meets_limits_on_the_augmented_system(bound) -> None:
    """The bound design's gain, mapped back to [plant, road, delay] and applied to the
    evaluation's augmented system, meets every limit: Lyapunov, not the SDP's X."""
    plant, r = bound["plant"], bound["result"]
    assert r.feasible and r.status == "optimal"
    m = lmi.bound_model(plant)
    Kz = m.augmented_gain(r.gain)
    aug = plant.aug
    b = aug.blocks
    idx = np.r_[b["plant"], b["inputs"]]
    Acl = aug.A.copy()
    Acl[:, idx] += aug.B @ Kz
    assert np.max(np.linalg.eigvals(Acl).real) < 0
    C = aug.C.copy()
    C[list(aug.force_rows)] = 0.0
    C[np.ix_(list(aug.force_rows), idx)] = Kz
    _, (t, _) = sla.matrix_balance(Acl, permute=False, separate=True)
    Xs = sla.solve_continuous_lyapunov(Acl / t[:, None] * t[None, :],
                                       -aug.W * np.outer(aug.E / t, aug.E / t))
    Cs = C * t[None, :]
    x90 = dict(zip(VARIABLES, LAMBDA90 * np.sqrt(np.einsum("ij,jk,ik->i", Cs, Xs, Cs)),
                   strict=True))
    limits = plant.scenario.limits.as_dict()
    for v in TABLE3_VARIABLES:
        if v not in ("xp1_acc", "xp2_acc"):
            assert x90[v] <= limits[v] * (1 + 1e-6), v
    achieved = max(x90["xp1_acc"], x90["xp2_acc"]) / limits["xp1_acc"]
    assert achieved == pytest.approx(r.achieved_comfort, rel=1e-5)
    # the bound and its own design agree: the optimum is pinned to the stated tolerance
    assert r.achieved_comfort >= r.comfort * (1 - lmi.BOUND_TOLERANCE)
    assert r.achieved_comfort <= r.comfort * (1 + 1e-3)


@pytest.mark.parametrize("mode", ["pareto", "penalty"])
def test_bound_is_below_every_feasible_search_design(bound, tmp_path: Path, mode: str) -> None:
    study = tune(80, storage=f"sqlite:///{tmp_path / 's.db'}", study_name="b", mode=mode).study
    df = trials_frame(study)
    feas = df[df.linear_feasible]  # the bound holds for every linearly feasible design
    assert len(feas) >= 5  # paper's buildability limits leave some 10 of 80 feasible
    assert (feas.comfort >= bound["result"].comfort * (1 - lmi.BOUND_TOLERANCE)).all()


def test_bound_is_cached(bound) -> None:
    out = bound["json"]
    assert out["comfort"] == pytest.approx(bound["result"].comfort, rel=1e-6)
    cached = json.loads(bound["cache"].read_text())
    assert next(iter(cached.values()))["comfort"] == out["comfort"]
    again = bound_json(bound["plant"], path=bound["cache"])
    assert again == out


@pytest.mark.slow
def test_impossible_limits_are_infeasible() -> None:
    """With road preview a 0.1 mm body bounce is reachable (the bound design's x90 is 0.17
    mm at the 10 mm limit), so the impossible set also caps the forces at 1 N."""
    s = load_scenario("paper")
    s = replace(s, name="impossible", limits=replace(s.limits, x=1e-4, f1=1.0, f2=1.0))
    r = lmi.comfort_bound(prepare(s))
    assert not r.feasible and r.status.startswith("infeasible")
    assert np.isnan(r.comfort) and r.gain is None


@pytest.mark.slow
def test_paper_table2_is_infeasible_and_names_a_limit() -> None:
    r = lmi.comfort_bound(prepare("paper-table2"))
    assert not r.feasible
    assert set(r.relax) <= set(TABLE3_VARIABLES) and "f1" in r.relax
    # relaxing f1 to the reported value is enough: its x90 exceeds the 500 N limit
    assert r.relax["f1"] > 500.0


def test_cli_json_shapes(capsys: pytest.CaptureFixture[str], bound) -> None:
    assert main(["crosscheck", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["method", "designs", "gain_designs_left_out"]
    d = out["designs"][0]
    assert set(d) == {"name", "trial", "status", "gain_rel_diff", "cost_rel_diff", "reason",
                      "passed"}
    assert d["status"] == "optimal" and d["gain_rel_diff"] < 1e-3 and d["passed"]


def test_crosscheck_of_a_study(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'c.db'}"
    tune(25, storage=url, study_name="cc")
    assert main(["crosscheck", "--study-name", "cc", "--storage", url, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["designs"]) >= 1
    assert all(d["status"] == "optimal" and d["gain_rel_diff"] < 1e-3 for d in out["designs"])
    assert all(d["name"].startswith("trial ") for d in out["designs"])


def test_solver_failure_is_a_clear_error(monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    def broken(problem, options=None):
        raise SolverError("the SDP solver failed: injected")

    monkeypatch.setattr(lmi, "solve_programme", broken)
    assert main(["bound", "--no-cache", "--json"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "injected" in err


@pytest.mark.slow
def test_run_prints_the_ratio_to_a_cached_bound(bound, tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    env = {**os.environ, "HALFCAR_BOUND_CACHE": str(bound["cache"])}
    env.pop("HALFCAR_NO_BOUND", None)
    r = subprocess.run([sys.executable, "-m", "halfcar_tune.cli", "run", "--trials", "30",
                        "--storage", f"sqlite:///{tmp_path / 'r.db'}", "--quiet", "--no-report",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, env=env,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    line = next(ln for ln in r.stdout.splitlines() if "x the LMI bound" in ln)
    best, ratio = float(line.split()[3]), float(line.split()[5])
    assert ratio >= 1 - lmi.BOUND_TOLERANCE
    # the first rung is the bound with paper's x90 caps (solved by the run), and the cached
    # Table 3 bound, which relaxes them, is its labelled second line
    assert "x the LMI bound with the x90 caps" in line
    table3 = next(ln for ln in r.stdout.splitlines() if ln.startswith("(the Table 3 bound"))
    t3_ratio = float(table3.split("the best design is ")[1].split()[0])
    assert t3_ratio == pytest.approx(best / bound["result"].comfort, rel=2e-3)
    assert t3_ratio >= ratio


@pytest.mark.slow
def test_bound_of_a_condition_that_fails_the_strict_solve() -> None:
    """Condition v10-base-2x of paper-robust: Clarabel (0.11) stops with a numerical error at
    the strict tolerances and solves it at the retry's; the bound is then optimal, its own
    gain reaches it, and it lies below the comfort of Table 5 on that condition (a design
    feasible there)."""
    from halfcar_tune.compute.robust import evaluate_robust_design, prepare_robust

    plant = prepare("paper-robust")
    rp = prepare_robust(plant)
    k = rp.names.index("v10-base-2x")
    r = lmi.comfort_bound(rp.plants[k])
    assert r.status == "optimal" and r.feasible
    assert r.achieved_comfort == pytest.approx(r.comfort, rel=1e-3)
    ev = evaluate_robust_design(rp, make_design(plant, "adm"))
    x90 = ev.x90[k]
    limits = plant.scenario.limits.as_dict()
    assert all(x90[v] <= limits[v] for v in TABLE3_VARIABLES)  # Table 5 is feasible there
    assert r.comfort < max(x90["xp1_acc"], x90["xp2_acc"]) / limits["xp1_acc"]


@pytest.mark.slow
def test_paper_literal_bound_solves(tmp_path: Path) -> None:
    """Issue 17 item 14: ``bound --scenario paper-literal`` failed ("Solver 'CLARABEL'
    failed"); solved with the acceleration limits rescaled, its value (0.3356) is its own
    gain's comfort to the stated tolerance and the gain meets every limit."""
    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.study.yardsticks.yardstick import bound_problem

    plant = prepare("paper-literal")
    r = lmi.comfort_bound(plant)
    assert r.feasible and r.status.startswith("optimal (solved with the acceleration limits")
    assert r.comfort == pytest.approx(0.3355, rel=3e-3)
    assert abs(r.comfort - r.achieved_comfort) <= r.tolerance * r.achieved_comfort
    assert bound_problem(plant, r) == ""
