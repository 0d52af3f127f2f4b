"""Local refinement: the solver on a closed-form problem, refined trials in real studies,
exact counts after a kill -9 during refinement."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from optuna.trial import TrialState

from halfcar_tune.model.scenario import TABLE3_VARIABLES
from halfcar_tune.study.engine.gain_refine import QUICK_GAIN_ENV
from halfcar_tune.study.engine.refine import SCREENED, plan_tasks, refine_budget
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.config import SCENARIO_WEIGHTS
from halfcar_tune.study.problem.front import hypervolume
from halfcar_tune.study.problem.local_solve import GAIN, HYPERVOLUME, local_solve
from halfcar_tune.study.problem.objectives import OBJECTIVES, TrialMeasures
from halfcar_tune.study.store.opening import load_existing_study
from tests.helpers import ROOT, cli, paper_without_buildable, states, wait_for_trials

# one pytest-xdist worker: the 120-trial refined_study is made once
pytestmark = pytest.mark.xdist_group("refined_study")


def _toy(x: np.ndarray) -> TrialMeasures:
    """comfort terms (x0 - 1)^2 + 0.1 and (x1 + 1)^2 + 0.1; force terms x0^2/4 and x1^2/4;
    handling constant; one Table 3 limit x2 <= 0.5 (as x2 - 0.5 <= 0)."""
    c = ((x[0] - 1) ** 2 + 0.1, (x[1] + 1) ** 2 + 0.1)
    f = (x[0] ** 2 / 4, x[1] ** 2 / 4)
    cons = {v: -1.0 for v in TABLE3_VARIABLES}
    cons["x"] = x[2] - 0.5
    return TrialMeasures(x90={}, comfort=max(c), handling=0.5, force=max(f), constraints=cons,
                         spectral_abscissa=-1.0,
                         parts={"comfort": c, "handling": (0.5, 0.5), "force": f})


def test_local_solve_reaches_the_closed_form_optimum() -> None:
    """Unconstrained, min max(c1, c2) is 0.1 at (1, -1); with force <= 0.0625 (|x| <= 0.5)
    it is (0.5^2) + 0.1 = 0.35 at (0.5, -0.5)."""
    bounds = [(-3.0, 3.0)] * 10
    x0 = np.zeros(10)
    free = local_solve(_toy, x0, bounds, "comfort", {}, max_iterations=50, step=1e-7)
    assert free.x is not None and free.value == pytest.approx(0.1, abs=1e-5)
    assert free.x[:2] == pytest.approx([1.0, -1.0], abs=1e-2)
    assert free.start_value == pytest.approx(1.1)
    capped = local_solve(_toy, x0, bounds, "comfort", {"force": 0.0625}, max_iterations=50,
                         step=1e-7)
    assert capped.x is not None and capped.value == pytest.approx(0.35, abs=1e-4)
    assert max(capped.x[0] ** 2, capped.x[1] ** 2) / 4 <= 0.0625 + 1e-12


@pytest.mark.parametrize("front", [[], [(0.2, 0.5, 0.1)], [(0.5, 0.5, 0.02), (0.15, 0.5, 0.2)]])
def test_local_solve_maximises_the_hypervolume_added(front: list[tuple[float, ...]]) -> None:
    """The toy's (comfort, force) front is the curve x = (a, -a): comfort (1 - a)^2 + 0.1,
    force a^2 / 4, handling 0.5. The hypervolume a design adds to ``front`` is largest, over
    every design, at the best point of that curve (found on a grid of 20,001 points)."""
    a = np.linspace(0.0, 1.0, 20_001)
    base = hypervolume(front)
    curve = [hypervolume([*front, (c, 0.5, f)]) - base
             for c, f in zip((1 - a) ** 2 + 0.1, a ** 2 / 4, strict=True)]
    x0 = np.zeros(10)
    x0[:2] = 0.9, -0.9
    r = local_solve(_toy, x0, [(-3.0, 3.0)] * 10, HYPERVOLUME, {}, max_iterations=60,
                    step=1e-7, front=np.array(front).reshape(-1, 3))
    assert r.x is not None
    assert -r.value == pytest.approx(max(curve), rel=1e-4)
    assert r.x[:2] == pytest.approx([a[int(np.argmax(curve))], -a[int(np.argmax(curve))]],
                                    abs=2e-2)


def test_local_solve_keeps_the_limits() -> None:
    """Starting at the limit x2 = 0.5 the solver never returns a point beyond it."""
    x0 = np.zeros(10)
    x0[2] = 0.5
    r = local_solve(_toy, x0, [(-3.0, 3.0)] * 10, "comfort", {}, max_iterations=30)
    assert r.x is not None and r.x[2] <= 0.5


def test_refine_budget() -> None:
    assert [refine_budget(n) for n in (1, 7, 8, 200, 320, 10_000)] == [0, 3, 4, 100, 100, 100]


@pytest.fixture(scope="module")
def refined_study(tmp_path_factory: pytest.TempPathFactory):
    url = f"sqlite:///{tmp_path_factory.mktemp('ref') / 's.db'}"
    # the refinement's plan on the problem it was written for: paper without its buildability
    # limits (under them the comfort task is planned again from a second start); the whole
    # gain refinement (its second start is planned while the comfort solve's result may
    # have left the front)
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv(QUICK_GAIN_ENV, raising=False)
        return tune(120, paper_without_buildable(), storage=url, study_name="r").study


def _feasible_values(trials) -> list[tuple[float, ...]]:
    return [tuple(t.values) for t in trials if t.state == TrialState.COMPLETE
            and all(v <= 0 for v in t.constraints.values())]


def test_refined_trials_are_feasible_and_beat_their_start(refined_study) -> None:
    study = refined_study
    assert states(study) == {"COMPLETE": 120}
    by_number = {t.number: t for t in study.trials}
    refined = [t for t in study.trials if "refine_key" in t.user_attrs]
    assert len(refined) >= refine_budget(120) - 3  # a task may find nothing better
    assert refined[0].user_attrs["refine_kind"] == "comfort"
    # then the gain solves from the comfort solve's result and from the scenario's weights,
    # then the hypervolume solves
    assert [t.user_attrs["refine_kind"] for t in refined[1:3]] == [GAIN, GAIN]
    assert refined[1].user_attrs["refined_from"] == refined[0].number
    assert by_number[refined[2].user_attrs["refined_from"]].user_attrs[
        "warm_start"] == SCENARIO_WEIGHTS
    # and the screened gain task (random starts: no start trial) among the hypervolume solves
    screened = [t for t in refined if t.user_attrs["refine_key"] == SCREENED]
    assert len(screened) == 1 and "refined_from" not in screened[0].user_attrs
    assert {t.user_attrs["refine_kind"] for t in refined[3:]
            if t.user_attrs["refine_key"] != SCREENED} == {HYPERVOLUME}
    assert all(v <= 0 for v in screened[0].constraints.values())
    for t in refined:
        if t.user_attrs["refine_key"] == SCREENED:
            continue
        start = by_number[t.user_attrs["refined_from"]]
        assert all(v <= 0 for v in t.constraints.values()), t.number
        if t.user_attrs["refine_kind"] in ("comfort", GAIN):
            assert t.values[0] < start.values[0]
            assert t.user_attrs["evaluations"] > 11
    # the best comfort is a refinement, and well below the global phase's
    glob = [t.values[0] for t in study.trials if "refine_key" not in t.user_attrs
            and all(v <= 0 for v in t.constraints.values())]
    best = min(t.values[0] for t in refined)
    assert best < 0.75 * min(glob)


def test_hypervolume_refinements_add_to_the_front(refined_study) -> None:
    """Each hypervolume task's design adds more hypervolume to the front of the trials
    before it (one worker: the front its task was planned on) than its start, so it lies
    outside what they dominate, and the refinement raises the hypervolume of the global
    phase's front by more than the best single sampled trial added."""
    trials = refined_study.trials
    by_number = {t.number: t for t in trials}
    hv_trials = [t for t in trials if t.user_attrs.get("refine_kind") == HYPERVOLUME]
    assert len(hv_trials) >= refine_budget(120) - 5  # comfort, three gain tasks, one spare
    for t in hv_trials:
        start = by_number[t.user_attrs["refined_from"]]
        earlier = [v for v in _feasible_values(trials[:t.number]) if v != tuple(start.values)]
        base = hypervolume(earlier)
        assert hypervolume([*earlier, t.values]) - base > (
            hypervolume([*earlier, start.values]) - base) * (1 + 1e-6), t.number
    glob = [t for t in trials if "refine_key" not in t.user_attrs]
    g = _feasible_values(glob)
    best_sampled = max(hypervolume(g) - hypervolume(g[:k] + g[k + 1:]) for k in range(len(g)))
    assert hypervolume(_feasible_values(trials)) - hypervolume(g) > 3 * best_sampled


def test_tasks_are_planned_from_the_front(refined_study) -> None:
    glob = [t for t in refined_study.trials if "refine_key" not in t.user_attrs]
    tasks = plan_tasks(glob, "pareto")
    assert len({t.key for t in tasks}) == len(tasks)
    assert tasks[0].kind == "comfort" and not tasks[0].caps
    assert {t.kind for t in tasks[1:]} == {HYPERVOLUME} and not any(t.caps for t in tasks)
    feas = {t.number: tuple(t.values) for t in glob
            if all(v <= 0 for v in t.constraints.values())}
    front = {v for v in feas.values()
             if not any(all(a <= b for a, b in zip(w, v, strict=True)) and w != v
                        for w in feas.values())}
    assert feas[tasks[0].start] in front and not tasks[0].front
    for task in tasks[1:]:
        assert feas[task.start] in front
        assert set(task.front) == front - {feas[task.start]}
    # the best comfort, then the best force and the best handling designs
    assert [feas[t.start] for t in tasks[:3]] == [
        min(front, key=lambda v: v[k]) for k in (0, 2, 1)]
    # the study ran the first tasks of this plan
    keys = [t.user_attrs["refine_key"] for t in refined_study.trials
            if "refine_key" in t.user_attrs]
    gains = [k for k in keys if k.startswith(f"{GAIN}@")]
    assert [k for k in keys if k not in gains][:3] == [t.key for t in tasks[:3]]
    assert keys[1] == gains[0]  # planned once the comfort solve had its result
    assert not any(t.kind == GAIN for t in tasks)  # the plan of the unrefined trials: none
    # the second gain task starts from the scenario's own weights (Table 5, trial 0)
    own = next(t for t in refined_study.trials
               if t.user_attrs.get("warm_start") == SCENARIO_WEIGHTS)
    assert f"{GAIN}@{own.number}" in gains or (
        f"refine:{GAIN}@{own.number}" in refined_study.user_attrs)


def test_no_refine_and_penalty_mode(tmp_path: Path) -> None:
    s = tune(40, storage=f"sqlite:///{tmp_path / 'a.db'}", study_name="n", refine=False).study
    assert not any("refine_key" in t.user_attrs for t in s.trials)
    p = tune(48, storage=f"sqlite:///{tmp_path / 'b.db'}", study_name="p", mode="penalty").study
    assert states(p) == {"COMPLETE": 48}
    refined = [t for t in p.trials if "refine_key" in t.user_attrs]
    assert refined
    glob = min(t.user_attrs["objectives"]["comfort"] for t in p.trials
               if "refine_key" not in t.user_attrs and all(v <= 0 for v in t.constraints.values()))
    assert min(t.values[0] for t in refined) < glob
    assert all(t.values[0] < 1 for t in refined)  # feasible: no penalty offset


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.0, 0.3])
def test_kill_9_during_refinement_resumes_exactly(tmp_path: Path, delay: float) -> None:
    """A run killed while it refines, rerun: exactly N complete trials, every earlier trial
    unchanged, and the refinement finished (at most one task's claim was lost)."""
    import time

    db = tmp_path / "k.db"
    url = f"sqlite:///{db}"
    n = 160  # 20 refinement tasks, about 1 s: the kill lands on the first or a later one
    args = ["run", "--trials", str(n), "--storage", url, "--study-name", "k", "--quiet",
            "--no-report", "--out", str(tmp_path / "o")]
    proc = subprocess.Popen([sys.executable, "-m", "halfcar_tune.cli", *args], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for_trials(db, proc, count=n - refine_budget(n) + 1)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = {t.number: (t.params, t.values) for t in load_existing_study("k", url).trials
              if t.state == TrialState.COMPLETE}
    assert len(before) < n
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    after = load_existing_study("k", url)
    assert states(after) == {"COMPLETE": n}
    assert all({t.number: (t.params, t.values) for t in after.trials}[k] == v
               for k, v in before.items())
    refined = [t for t in after.trials if "refine_key" in t.user_attrs]
    assert len(refined) >= refine_budget(n) - 3
    assert len({t.user_attrs["refine_key"] for t in refined}) == len(refined)
    assert not math.isnan(refined[0].values[0])


def test_penalty_multistart_gives_its_best_starts_full_iterations(refined_study) -> None:
    """Planning a penalty study's tasks: the three best feasible designs first, each with the
    full iterations, the rest with the capped count (the study's own trials stand in)."""
    from halfcar_tune.study.problem.local_solve import CAPPED_ITERATIONS, MAX_ITERATIONS

    trials = [t for t in refined_study.trials if "refine_key" not in t.user_attrs]
    for t in trials:  # read them as penalty trials: objectives in the attributes
        t.user_attrs["objectives"] = dict(zip(OBJECTIVES, t.values, strict=True))
    tasks = plan_tasks(trials, "penalty")
    assert [t.iterations for t in tasks[:4]] == [MAX_ITERATIONS] * 3 + [CAPPED_ITERATIONS]
    comforts = [t.user_attrs["objectives"]["comfort"] for t in trials
                if all(v <= 0 for v in t.constraints.values())]
    assert tasks[0].start == min((t for t in trials if all(
        v <= 0 for v in t.constraints.values())), key=lambda t: t.values[0]).number
    assert len(tasks) == len(comforts)


def test_hypervolume_solve_moves_on_a_dense_front() -> None:
    """On a dense front a start adds about 1e-8 of the volume: the solve still improves
    on it by some per cent (with SLSQP's absolute tolerance at 1e-9 it stopped at its first
    step, as 18 of the 40 tasks of a 2000-trial study did)."""
    a = np.linspace(0.0, 1.0, 2000)
    front = np.column_stack([(1 - a) ** 2 + 0.1, np.full(a.size, 0.5), a ** 2 / 4])
    x0 = np.zeros(10)
    x0[:2] = 0.6, -0.6
    start = np.array([(1 - 0.6) ** 2 + 0.1, 0.5, 0.6 ** 2 / 4])
    added = hypervolume(np.vstack([front, start])) - hypervolume(front)
    assert 0 < added < 1e-8
    r = local_solve(_toy, x0, [(-3.0, 3.0)] * 10, HYPERVOLUME, {}, max_iterations=30,
                    step=1e-7, front=front)
    assert r.start_value == pytest.approx(-added, rel=1e-6)
    assert r.x is not None and r.value < 1.02 * r.start_value


def test_the_front_alone_gives_the_whole_plan(refined_study) -> None:
    """A worker plans from the feasible front only (it keeps the front between claims):
    the same tasks, in the same order, as from every trial."""
    from halfcar_tune.study.problem.front import pareto_mask

    trials = refined_study.trials
    feas = [t for t in trials if all(v <= 0 for v in t.constraints.values())]
    keep = pareto_mask(np.array([t.values for t in feas]))
    front = [t for t, k in zip(feas, keep, strict=True) if k]
    assert len(front) < len(trials) / 2
    whole, part = plan_tasks(trials, "pareto"), plan_tasks(front, "pareto")
    assert [(t.key, t.front) for t in part] == [(t.key, t.front) for t in whole]


@pytest.mark.slow
def test_two_workers_refine_their_share(tmp_path: Path) -> None:
    """With --jobs 2 the refinement takes its share of the trials: each worker sees the
    other's trials a batch late, and near the start of the refinement it now writes every
    trial, so that it starts refining on time (before: 36 of 100 refined, the rest sampled
    while the count lagged)."""
    s = tune(200, storage=f"sqlite:///{tmp_path / 'j.db'}", study_name="j", jobs=2).study
    assert states(s) == {"COMPLETE": 200}
    refined = [t for t in s.trials if "refine_key" in t.user_attrs]
    assert len(refined) >= refine_budget(200) - 10
    assert len({t.user_attrs["refine_key"] for t in refined}) == len(refined)
    assert len({t.user_attrs["worker"] for t in refined}) == 2  # both workers refine
