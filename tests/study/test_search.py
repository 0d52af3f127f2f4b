"""The weight search: storage, resume, workers, reproducibility, failures, CSVs, bad input."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
from optuna.trial import TrialState

import halfcar_tune
from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.errors import DesignError, StudyError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.engine import worker
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.problem.front import pareto_mask
from halfcar_tune.study.problem.objectives import INFEASIBLE_OFFSET, OBJECTIVES, measure
from halfcar_tune.study.store.opening import load_existing_study
from halfcar_tune.study.tables.results import (
    GAIN_COLUMNS,
    ROBUST_COLUMNS,
    VERIFY_COLUMNS,
    pareto_frame,
    trials_frame,
)
from tests.helpers import ROOT, cli, postgres_url, states, wait_for_trials


def sqlite_url(tmp_path: Path, name: str = "s.db") -> str:
    return f"sqlite:///{tmp_path / name}"


# ---------------------------------------------------------------------------- Pareto logic
def test_pareto_mask_synthetic() -> None:
    pts = np.array([[1, 5, 1], [2, 2, 2], [3, 1, 3], [2, 2, 2], [3, 3, 3], [1, 5, 2]], float)
    assert pareto_mask(pts).tolist() == [True, True, True, True, False, False]


@pytest.mark.parametrize(("seed", "n", "grid"), [(4, 200, 0), (5, 700, 0), (6, 600, 5)])
def test_pareto_mask_random_against_brute_force(seed: int, n: int, grid: int) -> None:
    """Against the definition, on more rows than one block and, with ``grid``, on integer
    points with many ties and duplicates."""
    rng = np.random.default_rng(seed)
    pts = rng.integers(0, grid, (n, 3)).astype(float) if grid else rng.random((n, 3))
    mask = pareto_mask(pts)
    le = np.all(pts[None, :, :] <= pts[:, None, :], axis=2)
    lt = np.any(pts[None, :, :] < pts[:, None, :], axis=2)
    assert mask.tolist() == (~np.any(le & lt, axis=1)).tolist()
    assert pareto_mask(pts[:0]).shape == (0,)


# ---------------------------------------------------------------------------- counts, resume
def test_top_up_to_exact_count(tmp_path: Path) -> None:
    url = sqlite_url(tmp_path)
    s = tune(25, storage=url, study_name="t").study
    assert states(s) == {"COMPLETE": 25}
    s = tune(40, storage=url, study_name="t").study
    assert states(s) == {"COMPLETE": 40}
    s = tune(40, storage=url, study_name="t").study
    assert states(s) == {"COMPLETE": 40}
    assert s.metric_names == ["comfort", "handling", "force"]  # what the dashboard shows
    first = s.trials[0]
    assert first.user_attrs["warm_start"] == "paper Table 5"
    x90 = halfcar_tune.evaluate(method="adm")
    assert first.user_attrs["x90"] == pytest.approx(x90, rel=1e-12)
    assert [first.params[f"w_{k}"] for k in TABLE3_VARIABLES] == [1, 1, 1, 6, 1, 3, 1, 2, 1, 8]
    # Table 3 and the default scenario's buildability limits, as the measure names them
    assert list(first.constraints) == list(
        measure(prepare("paper"), "adm", Weights()).constraints)
    assert set(TABLE3_VARIABLES) <= set(first.constraints)
    assert np.isfinite(first.user_attrs["spectral_abscissa"])
    assert first.user_attrs["spectral_abscissa"] < 0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [11, 12])
def test_resume_after_kill_9(tmp_path: Path, seed: int) -> None:
    """A run killed at a random moment, then rerun, ends with the exact count, nothing left
    RUNNING, and the trials completed before the kill unchanged."""
    db = tmp_path / "k.db"
    url = f"sqlite:///{db}"
    args = ["run", "--trials", "400", "--storage", url, "--study-name", "k", "--quiet",
            "--no-report", "--out", str(tmp_path / "out")]
    delay = np.random.default_rng(seed).uniform(0.0, 2.0)
    proc = subprocess.Popen([sys.executable, "-m", "halfcar_tune.cli", *args], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for_trials(db, proc)
    time.sleep(delay)  # a random moment once trials are being written
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = load_existing_study("k", url)
    done = [(t.number, t.params, t.values) for t in before.get_trials()
            if t.state == TrialState.COMPLETE]
    assert 0 < len(done) < 400, f"kill at {delay:.2f} s left {len(done)} trials"
    r = cli(*args)
    assert r.returncode == 0, r.stderr
    after = load_existing_study("k", url)
    assert states(after) == {"COMPLETE": 400}
    kept = {t.number: (t.params, t.values) for t in after.get_trials()}
    for number, params, values in done:
        assert kept[number] == (params, values)


@pytest.mark.slow
def test_ctrl_c_stops_cleanly_and_resumes(tmp_path: Path) -> None:
    url = sqlite_url(tmp_path)
    args = ["run", "--trials", "2000", "--storage", url, "--study-name", "c", "--quiet",
            "--no-report", "--out", str(tmp_path / "out"), "--sampler", "random"]
    proc = subprocess.Popen([sys.executable, "-m", "halfcar_tune.cli", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_trials(tmp_path / "s.db", proc)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in out and "best comfort" in out
    assert "Traceback" not in err
    n = states(load_existing_study("c", url))
    assert set(n) == {"COMPLETE"} and 0 < n["COMPLETE"] < 2000
    r = cli(*[a if a != "2000" else str(n["COMPLETE"] + 30) for a in args])
    assert r.returncode == 0, r.stderr
    assert states(load_existing_study("c", url)) == {"COMPLETE": n["COMPLETE"] + 30}


# ---------------------------------------------------------------------------- workers
@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sqlite", "journal"])
def test_parallel_workers_exact_count(tmp_path: Path, kind: str) -> None:
    url = sqlite_url(tmp_path) if kind == "sqlite" else f"journal:{tmp_path / 'j.journal'}"
    r = cli("run", "--trials", "120", "--jobs", "2", "--storage", url, "--study-name", "p",
            "--quiet", "--no-report", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert "locked" not in r.stderr
    study = load_existing_study("p", url)
    assert states(study) == {"COMPLETE": 120}
    numbers = [t.number for t in study.trials]
    assert sorted(numbers) == list(range(120))
    # both worker processes contributed
    workers = {t.user_attrs["worker"] for t in study.trials}
    # a worker is host:pid:slot:uuid (issue 17 item 6), slots 0 and 1
    assert len(workers) == 2 and {w.split(":")[2] for w in workers} == {"0", "1"}


@pytest.mark.slow
@pytest.mark.postgres
def test_postgres_four_workers(tmp_path: Path) -> None:
    url = postgres_url()
    if url is None:
        pytest.skip("no PostgreSQL server answers on 127.0.0.1:5432 (database test)")
    name = f"pg-{os.getpid()}-{time.time_ns()}"
    try:
        r = cli("run", "--trials", "100", "--jobs", "4", "--storage", url, "--study-name", name,
                "--quiet", "--no-report", "--out", str(tmp_path / "out"))
        assert r.returncode == 0, r.stderr
        study = load_existing_study(name, url)
        assert states(study) == {"COMPLETE": 100}
        assert sorted(t.number for t in study.trials) == list(range(100))
    finally:
        try:
            optuna.delete_study(study_name=name, storage=url)
        except Exception:
            pass


# ---------------------------------------------------------------------------- reproducibility
def _params(study: optuna.Study, n: int) -> list[tuple[float, ...]]:
    return [tuple(t.params[f"w_{k}"] for k in TABLE3_VARIABLES) for t in study.trials[:n]]


@pytest.mark.slow
@pytest.mark.parametrize("sampler", ["auto", "tpe"])
def test_same_seed_same_parameters(tmp_path: Path, sampler: str) -> None:
    """The first 20 sampled parameter sets (after the 21 warm-start trials) repeat in a new
    process with the same seed, and differ with another."""
    runs = {}
    for label, seed in (("a", 5), ("b", 5), ("c", 6)):
        url = sqlite_url(tmp_path, f"{label}.db")
        r = cli("run", "--trials", "41", "--seed", str(seed), "--storage", url, "--sampler",
                sampler, "--study-name", "r", "--quiet", "--no-report", "--no-refine",
                "--out", str(tmp_path / label))
        assert r.returncode == 0, r.stderr
        runs[label] = _params(load_existing_study("r", url), 41)
    assert runs["a"] == runs["b"]
    assert runs["a"][:21] == runs["c"][:21]  # the warm start
    assert all(x != y for x, y in zip(runs["a"][21:], runs["c"][21:], strict=True))


# ---------------------------------------------------------------------------- failures
def test_failing_designs_become_fail_trials(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                            ) -> None:
    real = objectives.measure
    calls = {"n": 0}

    def flaky(plant, method, weights, **kw):
        calls["n"] += 1
        if calls["n"] % 4 == 0:
            raise DesignError("injected: the Riccati equation has no stabilising solution")
        return real(plant, method, weights, **kw)

    monkeypatch.setattr(objectives, "measure", flaky)
    s = tune(30, storage=sqlite_url(tmp_path), study_name="f").study
    st = states(s)
    assert st["COMPLETE"] == 30 and st["FAIL"] >= 7
    fails = [t for t in s.trials if t.state == TrialState.FAIL]
    assert all("injected" in t.user_attrs["fail_reason"] for t in fails)
    df = trials_frame(s)
    assert (df[df.state == "FAIL"].fail_reason.str.contains("injected")).all()


# ---------------------------------------------------------------------------- CSVs
@pytest.mark.slow
def test_csv_columns_and_pareto_front(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HALFCAR_NO_VERIFY", raising=False)  # the real time-domain check
    url = sqlite_url(tmp_path)
    r = tune(60, storage=url, study_name="e")
    assert r.unverified is None and r.verification is not None and r.verification.verified > 0
    r = cli("export", "--study-name", "e", "--storage", url, "--out", str(tmp_path / "x"))
    assert r.returncode == 0, r.stderr
    trials = pd.read_csv(tmp_path / "x" / "trials.csv")
    expected = ["number", "state", *[f"w_{n}" for n in TABLE3_VARIABLES], "weighting",
                "design_gain", "weights_file", *OBJECTIVES,
                "feasible", *[f"x90_{v}" for v in VARIABLES], "fail_reason", "refined_from",
                "refine_kind", "evaluations", *GAIN_COLUMNS, *ROBUST_COLUMNS,
                *VERIFY_COLUMNS]
    assert list(trials.columns) == expected
    assert len(trials) == 60
    pareto = pd.read_csv(tmp_path / "x" / "pareto.csv")
    assert list(pareto.columns) == expected
    assert len(pareto) > 0 and pareto.feasible.all()
    assert pareto.comfort.is_monotonic_increasing
    feas = trials[trials.feasible][list(OBJECTIVES)].to_numpy()
    for row in pareto[list(OBJECTIVES)].to_numpy():
        assert not np.any(np.all(feas <= row, axis=1) & np.any(feas < row, axis=1))
    # the recorded feasibility agrees with the x90 columns and the limits: a linearly
    # feasible design meets every Table 3 and travel/tyre limit (the gain's own limits are
    # not x90s), and a feasible one is linearly feasible and passed in time domain
    s = halfcar_tune.compute.evaluate.prepare("paper").scenario
    limits = {**s.limits.as_dict(), **dict(s.buildable.response_limits)}
    recomputed = np.all([trials[f"x90_{v}"] <= limit for v, limit in limits.items()], axis=0)
    assert (recomputed | ~trials.linear_feasible).all()
    assert (trials.linear_feasible | ~trials.feasible).all()
    assert (trials.feasible == trials.linear_feasible & (trials.verified != "fail")).all()
    assert (pareto.verified == "pass").all()  # the offered front: verified designs that pass
    # comfort from the x90 columns
    assert np.allclose(trials.comfort, np.maximum(trials.x90_xp1_acc, trials.x90_xp2_acc) / 0.2)
    assert pareto_frame(trials_frame(load_existing_study("e", url))).shape[0] == len(pareto)


def test_penalty_mode_ranks_feasible_first(tmp_path: Path) -> None:
    s = tune(60, storage=sqlite_url(tmp_path), study_name="pen", mode="penalty").study
    df = trials_frame(s)
    assert "score" in df.columns
    feas, infeas = df[df.feasible], df[~df.feasible & (df.state == "COMPLETE")]
    assert len(feas) > 0 and len(infeas) > 0  # both kinds, so the ordering is tested
    assert feas.score.max() < infeas.score.min()
    assert s.metric_names == ["score"]
    assert (infeas.score >= INFEASIBLE_OFFSET).all()
    assert np.allclose(feas.score, feas.comfort)


# ---------------------------------------------------------------------------- bad input
def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--scenario", "nope"], "unknown scenario 'nope'"),
        (["--trials", "0"], "must be at least 1"),
        (["--storage", "mysql+nothing:/x"], "unsupported storage URL"),
        (["--storage", "sqlite:/relative.db"], "sqlite:///"),
        (["--sampler", "cma"], "invalid choice"),
    ],
)
def test_bad_arguments_leave_the_study_untouched(tmp_path: Path, args: list[str],
                                                 match: str) -> None:
    db = tmp_path / "keep.db"
    url = f"sqlite:///{db}"
    tune(22, storage=url, study_name="paper-adm-pareto")
    digest = _digest(db)
    full = ["run", "--storage", url, "--quiet", "--no-report", "--out", str(tmp_path / "o"), *args]
    r = cli(*full)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and match in r.stderr, r.stderr
    assert _digest(db) == digest
    assert states(load_existing_study("paper-adm-pareto", url)) == {"COMPLETE": 22}


def test_unwritable_out_leaves_the_study_untouched(tmp_path: Path) -> None:
    db = tmp_path / "keep.db"
    url = f"sqlite:///{db}"
    tune(22, storage=url, study_name="paper-adm-pareto")
    digest = _digest(db)
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = cli("run", "--trials", "30", "--storage", url, "--out", str(blocker / "sub"))
    assert r.returncode == 2 and "--out" in r.stderr and r.stderr.count("\n") == 1
    assert _digest(db) == digest


def test_mismatched_resume_is_refused(tmp_path: Path) -> None:
    url = sqlite_url(tmp_path)
    tune(22, storage=url, study_name="m")
    with pytest.raises(StudyError, match="was made with mode='pareto'"):
        tune(30, storage=url, study_name="m", mode="penalty")


def test_export_unknown_study(tmp_path: Path) -> None:
    url = sqlite_url(tmp_path)
    tune(21, storage=url, study_name="exists")
    r = cli("export", "--study-name", "nope", "--storage", url)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "no study 'nope'" in r.stderr and "exists" in r.stderr


def test_stale_running_trials_are_swept_and_requeued(tmp_path: Path) -> None:
    """A RUNNING trial left by another tool (older than the grace period) is marked failed at
    start-up and its parameters run again."""
    import datetime

    from optuna.distributions import FloatDistribution

    url = sqlite_url(tmp_path)
    s = tune(21, storage=url, study_name="z").study
    params = {f"w_{k}": 0.5 for k in TABLE3_VARIABLES}
    old = datetime.datetime.now() - datetime.timedelta(seconds=worker.STALE_RUNNING_GRACE + 60)
    stale = optuna.trial.create_trial(
        state=TrialState.RUNNING, params=params,
        distributions={k: FloatDistribution(1e-3, 1e3, log=True) for k in params})
    stale.datetime_start = old
    s._storage.create_new_trial(s._study_id, template_trial=stale)
    s = tune(23, storage=url, study_name="z").study
    st = states(s)
    assert st == {"COMPLETE": 23, "FAIL": 1}
    failed = next(t for t in s.trials if t.state == TrialState.FAIL)
    assert "stale RUNNING" in failed.user_attrs["fail_reason"]
    rerun = [t for t in s.trials if t.params == params and t.state == TrialState.COMPLETE]
    assert len(rerun) == 1 and rerun[0].user_attrs["requeued"] == "swept RUNNING trial"


def test_the_cli_offers_every_sampler() -> None:
    """The CLI's --sampler choices (a literal list, to keep optuna out of its start-up) are
    the samplers the search knows."""
    import argparse

    from halfcar_tune.cli.app import build_parser
    from halfcar_tune.study.problem.config import SAMPLERS

    run = next(a for a in build_parser()._actions
               if isinstance(a, argparse._SubParsersAction))
    (sampler,) = [a for a in run.choices["run"]._actions if a.dest == "sampler"]
    assert tuple(sampler.choices) == SAMPLERS
