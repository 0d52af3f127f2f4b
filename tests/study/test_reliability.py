"""Regressions of the hardening issue: orphaned workers, endless failing runs, racing creators,
mixed models, duplicated warm starts, foreign code, escaping names, signals, bad input.

Each test here reproduced its failure on the code before the fix.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from halfcar_tune.errors import StudyError
from halfcar_tune.model.scenario import TABLE3_VARIABLES
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.store.opening import load_existing_study
from tests.helpers import ROOT, cli, postgres_url, states, wait_for_trials

PY = sys.executable


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _complete(study: optuna.Study) -> dict[int, tuple[dict[str, float], list[float]]]:
    return {t.number: (t.params, list(t.values)) for t in study.get_trials()
            if t.state == TrialState.COMPLETE}


# ------------------------------------------------------------------ 1. kill -9 of the parent
@pytest.mark.slow
def test_kill_9_of_the_parent_loses_nothing(tmp_path: Path) -> None:
    """Workers die with their parent; reading the file meanwhile loses no trial; the rerun
    tops up to exactly N with every earlier complete trial unchanged."""
    db = tmp_path / "ck.db"
    url = f"sqlite:///{db}"
    args = ["run", "--trials", "3000", "--jobs", "2", "--no-report", "--quiet", "--storage",
            url, "--study-name", "ck", "--out", str(tmp_path / "out")]
    proc = subprocess.Popen([PY, "-m", "halfcar_tune.cli", *args], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for_trials(db, proc, 60)
    workers = [p for p in _children(proc.pid) if _alive(p)]
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    t0 = time.monotonic()
    while any(_alive(p) for p in workers) and time.monotonic() - t0 < 10:
        r = cli("export", "--study-name", "ck", "--storage", url, "--out", str(tmp_path / "x"))
        assert r.returncode == 0, r.stderr
    orphans = [p for p in workers if _alive(p)]
    for p in orphans:
        os.kill(p, signal.SIGKILL)
    assert not orphans, f"workers outlived their parent by 10 s: {orphans}"
    before = _complete(load_existing_study("ck", url))
    assert 0 < len(before) < 3000
    r = cli(*[a if a != "3000" else str(len(before) + 40) for a in args])
    assert r.returncode == 0, r.stderr
    after = load_existing_study("ck", url)
    assert states(after) == {"COMPLETE": len(before) + 40}
    kept = _complete(after)
    assert all(kept[n] == v for n, v in before.items())


# ------------------------------------------------------------------ 3. failure budget
def test_run_stops_when_no_design_can_be_computed(tmp_path: Path) -> None:
    scenario = tmp_path / "heavy.toml"
    scenario.write_text('name = "heavy"\n[vehicle]\nm = 1e308\n')
    url = f"sqlite:///{tmp_path / 'h.db'}"
    r = cli("run", "--trials", "5", "--scenario", str(scenario), "--storage", url, "--quiet",
            "--no-report", "--out", str(tmp_path / "o"), timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "not stabilisable" in r.stderr
    st = states(load_existing_study("heavy-adm-pareto", url))
    assert set(st) == {"FAIL"} and 50 <= st["FAIL"] <= 60


# ------------------------------------------------------------------ 4. atomic creation
def test_study_killed_during_creation_resumes(tmp_path: Path) -> None:
    """A creator killed after create_study but before every attribute was written."""
    url = f"sqlite:///{tmp_path / 's.db'}"
    study = optuna.create_study(storage=url, study_name="half", directions=["minimize"] * 3)
    study.set_user_attr("scenario", "paper")
    s = tune(25, storage=url, study_name="half").study
    assert states(s) == {"COMPLETE": 25}
    assert s.user_attrs["method"] == "adm" and s.user_attrs["mode"] == "pareto"


def _create(args: tuple[str, ...]) -> str:
    from halfcar_tune.model.scenario import load_scenario
    from halfcar_tune.study.problem.config import SearchConfig
    from halfcar_tune.study.store.opening import open_or_create_study

    url, name, start, *options = args
    kw = dict(o.split("=") for o in options)
    config = SearchConfig(scenario=load_scenario("paper"), study_name=name, storage=url, **kw)
    while time.time() < float(start):
        pass
    try:
        study, _ = open_or_create_study(config)
    except StudyError as exc:
        return f"error: {exc}"
    return str(study.user_attrs.get("method"))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_concurrent_creators_all_succeed(tmp_path: Path, kind: str) -> None:
    import multiprocessing as mp

    if kind == "postgresql":
        url = postgres_url()
        if url is None:
            pytest.skip("no PostgreSQL server answers on 127.0.0.1:5432 (database test)")
    else:
        url = f"sqlite:///{tmp_path / 'race.db'}"
    names = [f"race-{os.getpid()}-{time.time_ns()}-{k}" for k in range(5)]
    try:
        with mp.get_context("spawn").Pool(4) as pool:
            pool.map(abs, range(4))  # workers up before the clock starts
            for name in names:
                start = time.time() + 0.3
                got = pool.map(_create, [(url, name, start)] * 4)
                assert got == ["adm"] * 4, got
    finally:
        if kind == "postgresql":
            for name in names:
                try:
                    optuna.delete_study(study_name=name, storage=url)
                except KeyError:
                    pass


@pytest.mark.slow
def test_racing_creators_with_different_options_never_delete_the_winner(tmp_path: Path
                                                                         ) -> None:
    """Four different commands create one study on a new file at once: one wins, the others
    are refused on one line, and nobody deletes the file the winner made."""
    import multiprocessing as mp

    options = [(), ("mode=penalty",), ("method=cm",), ("comfort=wk",)]
    with mp.get_context("spawn").Pool(4) as pool:
        pool.map(abs, range(4))
        for k in range(4):
            url = f"sqlite:///{tmp_path / f'm{k}.db'}"
            start = str(time.time() + 0.3)
            got = pool.map(_create, [(url, "m", start, *o) for o in options])
            winners = [g for g in got if not g.startswith("error")]
            assert len(winners) == 1, got
            assert all("was made with" in g for g in got if g.startswith("error")), got
            study = load_existing_study("m", url)
            assert study.user_attrs["created_by"] and len(study.trials) == 0
            assert (tmp_path / f"m{k}.db.budget-lock").exists()


# ------------------------------------------------------------------ 5. one model per study
def test_resume_with_another_model_is_refused(tmp_path: Path) -> None:
    from halfcar_tune.model.scenario import load_scenario

    base = Path(load_scenario("paper").source).read_text()
    fast = tmp_path / "paper.toml"
    fast.write_text(base.replace("speed = 20.0", "speed = 35.0"))
    assert "speed = 35.0" in fast.read_text()
    url = f"sqlite:///{tmp_path / 's.db'}"
    tune(21, storage=url, study_name="one")
    with pytest.raises(StudyError, match=r"road\.speed.*20.*35"):
        tune(30, fast, storage=url, study_name="one")
    assert states(load_existing_study("one", url)) == {"COMPLETE": 21}
    # the same scenario, read again, resumes
    assert states(tune(23, storage=url, study_name="one").study) == {"COMPLETE": 23}


# ------------------------------------------------------------------ 6. one warm start per study
def test_concurrent_identical_runs_share_one_warm_start(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'w.db'}"
    args = [PY, "-m", "halfcar_tune.cli", "run", "--trials", "60", "--storage", url,
            "--study-name", "w", "--quiet", "--no-report"]
    procs = [subprocess.Popen([*args, "--out", str(tmp_path / f"o{k}")], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for k in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    study = load_existing_study("w", url)
    assert states(study) == {"COMPLETE": 60}
    labels = [t.user_attrs["warm_start"] for t in study.trials if "warm_start" in t.user_attrs]
    assert len(labels) == 21 and len(set(labels)) == 21
    # a gain design keeps its start's weights as parameters (the sampler's space): every
    # other trial has parameters of its own
    gains = [t for t in study.trials if "design_gain" in t.user_attrs]
    params = [tuple(t.params[f"w_{k}"] for k in TABLE3_VARIABLES) for t in study.trials
              if "design_gain" not in t.user_attrs]
    assert len(set(params)) == len(params), "duplicate parameter sets"
    for t in gains:
        assert t.params == study.trials[t.user_attrs["refined_from"]].params


# ------------------------------------------------------------------ 8. no foreign code
def test_bound_process_ignores_a_package_in_the_working_directory(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch
                                                                  ) -> None:
    from halfcar_tune.model.scenario import load_scenario
    from halfcar_tune.study.yardsticks import yardstick

    planted = tmp_path / "halfcar_tune"
    planted.mkdir()
    marker = tmp_path / "planted-ran"
    (planted / "__init__.py").write_text(f"open({str(marker)!r}, 'w').write('x')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("HALFCAR_NO_BOUND", raising=False)
    monkeypatch.setattr(yardstick, "cached_bound", lambda plant: None)
    monkeypatch.setenv("HALFCAR_BOUND_CACHE", str(tmp_path / "cache.json"))
    proc = yardstick.start_bound(load_scenario("paper"))
    assert proc is not None
    try:
        proc.wait(timeout=4)
    except subprocess.TimeoutExpired:
        pass
    finally:
        proc.kill()
        proc.wait()
    assert not marker.exists(), "the bound process imported the planted package"


# ------------------------------------------------------------------ 9. names stay in reports/
def test_study_name_cannot_escape_the_reports_folder(tmp_path: Path) -> None:
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    url = f"sqlite:///{tmp_path / 's.db'}"
    for name in ("../../escaped-study", str(tmp_path / "abs-study")):
        r = cli("run", "--trials", "21", "--storage", url, "--study-name", name, "--quiet",
                "--no-report", cwd=work)
        assert r.returncode == 0, r.stderr
    outside = sorted(p.name for p in tmp_path.iterdir())
    assert outside == ["a", "s.db", "s.db.budget-lock"], outside
    written = sorted(p.name for p in (work / "reports").iterdir())
    assert len(written) == 2 and all("/" not in n and not n.startswith(".") for n in written)


# ------------------------------------------------------------------ 10. clear errors
@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--seed", "-1"], "--seed"),
        (["--storage", "postgresql://postgres@127.0.0.1:1/none"], "cannot open"),
    ],
)
def test_bad_run_leaves_nothing_behind(tmp_path: Path, extra: list[str], match: str) -> None:
    work = tmp_path / "w"
    work.mkdir()
    args = ["run", "--trials", "21", "--quiet", "--storage", "sqlite:///studies/x.db", *extra]
    r = cli(*args, cwd=work, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and match in r.stderr and "Traceback" not in r.stderr
    assert "complete trials" not in r.stdout
    assert list(work.iterdir()) == []


# ------------------------------------------------------------------ 11. SIGINT to the parent
@pytest.mark.slow
def test_sigint_to_the_parent_alone_stops_the_workers(tmp_path: Path) -> None:
    db = tmp_path / "i.db"
    url = f"sqlite:///{db}"
    proc = subprocess.Popen([PY, "-m", "halfcar_tune.cli", "run", "--trials", "3000", "--jobs",
                             "2", "--storage", url, "--study-name", "i", "--quiet",
                             "--no-report", "--out", str(tmp_path / "o")], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_trials(db, proc, 60)
    os.kill(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 130, err
    assert "interrupted" in out
    with sqlite3.connect(db) as c:
        n = c.execute("select count(*) from trials where state = 'COMPLETE'").fetchone()[0]
    assert 0 < n < 3000


# ------------------------------------------------------------------ 10. a full disk
def _file_size_limit(limit: int) -> None:
    import resource

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sqlite", "journal"])
def test_full_disk_while_writing_the_study(tmp_path: Path, kind: str) -> None:
    """Writes past the limit fail with EFBIG, as on a full disk: one line, exit 2, and every
    trial written before is intact; the rerun tops up."""
    path = tmp_path / ("f.db" if kind == "sqlite" else "f.journal")
    url = f"sqlite:///{path}" if kind == "sqlite" else f"journal:{path}"
    tune(25, storage=url, study_name="f")
    before = _complete(load_existing_study("f", url))
    files = [p for p in (path, path.with_name(path.name + "-wal")) if p.exists()]
    limit = max(p.stat().st_size for p in files) + 1_500_000  # tens or hundreds of trials
    r = cli("run", "--trials", "3000", "--storage", url, "--study-name", "f", "--quiet",
            "--no-report", "--out", str(tmp_path / "o"), timeout=300,
            preexec_fn=lambda: _file_size_limit(limit))
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert "cannot write" in r.stderr and ("full" in r.stderr or "too large" in r.stderr)
    mid = _complete(load_existing_study("f", url))
    assert len(before) < len(mid) < 3000
    assert all(mid[n] == v for n, v in before.items())
    r = cli("run", "--trials", str(len(mid) + 5), "--storage", url, "--study-name", "f",
            "--quiet", "--no-report", "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    after = _complete(load_existing_study("f", url))
    assert len(after) == len(mid) + 5 and all(after[n] == v for n, v in mid.items())


# ------------------------------------------------------------------ found by the fresh-clone tester
def test_a_journal_record_optuna_cannot_replay_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "j.journal"
    url = f"journal:{path}"
    tune(21, storage=url, study_name="j")
    lines = path.read_bytes().splitlines(keepends=True)
    for bad in (b'{"op_code": 99, "foo": 1}\n', b'{"op_code": 4}\n'):
        path.write_bytes(b"".join([*lines[:10], bad, *lines[10:]]))
        before = path.read_bytes()
        for cmd in (["run", "--trials", "30"], ["export"]):
            r = cli(*cmd, "--storage", url, "--study-name", "j", "--quiet" if cmd[0] == "run"
                    else "--out", *([] if cmd[0] != "run" else ["--no-report"]),
                    *([str(tmp_path / "o")] if cmd[0] == "export" else []))
            assert r.returncode == 2, r.stderr
            assert r.stderr.count("\n") == 1 and "cannot replay" in r.stderr, r.stderr
            assert path.read_bytes() == before


def test_a_tiny_mass_is_one_line_and_leaves_no_study(tmp_path: Path) -> None:
    scenario = tmp_path / "light.toml"
    scenario.write_text('name = "light"\n[vehicle]\nm = 1e-308\n')
    r = cli("run", "--trials", "5", "--scenario", str(scenario), "--storage",
            f"sqlite:///{tmp_path / 'l.db'}", "--quiet", "--no-report", "--out",
            str(tmp_path / "o"), timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert "overflow" in r.stderr and "Warning" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["light.toml"]


def test_a_300_character_study_name(tmp_path: Path) -> None:
    name = "B" * 300
    r = cli("run", "--trials", "21", "--storage", f"sqlite:///{tmp_path / 's.db'}",
            "--study-name", name, "--quiet", "--no-report", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (folder,) = (tmp_path / "reports").iterdir()
    assert len(folder.name) <= 100 and (folder / "trials.csv").is_file()


def test_a_linear_algebra_failure_is_an_evaluation_error(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """The tester's m = 1e-308 raised LinAlgError out of the design; any such failure is an
    EvaluationError, stored as a FAIL trial."""
    import numpy as np

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.errors import EvaluationError
    from halfcar_tune.model.scenario import Weights
    from halfcar_tune.study.problem import objectives

    def broken(*args: object, **kw: object) -> None:
        raise np.linalg.LinAlgError("Array must not contain infs or NaNs")

    monkeypatch.setattr(objectives, "evaluate_design", broken)
    with pytest.raises(EvaluationError, match="linear algebra failed: Array must not"):
        objectives.measure(prepare("paper"), "adm", Weights())
