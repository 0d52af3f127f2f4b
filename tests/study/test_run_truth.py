"""Regressions of issue 17 ("Nothing printed that is not true"), items 1, 3, 6, 7, 8 and 10:
planted modules in the working folder, runs that stop short, refinement claims, the warm
start with workers, a stale journal lock, storages and inputs that are not what they claim.

Each test here reproduced its failure on the code before the fix.
"""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import ROOT, cli

PY = sys.executable

_PLANTED = ("struct", "signal", "socket", "pickle", "threading", "locale", "selectors")


def _launcher(tmp_path: Path) -> Path:
    """A script that starts the command as the installed ``halfcar-tune`` does (its own
    folder, not the working folder, first on ``sys.path``)."""
    folder = tmp_path / "bin"
    folder.mkdir()
    script = folder / "halfcar-tune"
    script.write_text("import sys\nfrom halfcar_tune.cli import console\n"
                      "if __name__ == '__main__':\n    console()\n")
    return script


def _installed(*args: str, cwd: Path, tmp_path: Path,
               timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``halfcar-tune ARGS`` started as the installed script is (the checkout's package)."""
    env = dict(os.environ, HALFCAR_NO_BOUND="1", PYTHONPATH=os.pathsep.join(
        filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    env.pop("PYTHONSAFEPATH", None)
    return subprocess.run([PY, str(_launcher(tmp_path)), *args], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=timeout)


def _complete_count(db: Path) -> int:
    with sqlite3.connect(db) as c:
        return int(c.execute("select count(*) from trials where state = 'COMPLETE'")
                   .fetchone()[0])


# ------------------------------------------------------------------ 1. planted modules
@pytest.mark.slow
def test_workers_do_not_import_modules_planted_in_the_working_folder(tmp_path: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    marker = tmp_path / "marker"
    for name in _PLANTED:
        (work / f"{name}.py").write_text(f"open({str(marker)!r}, 'a').write('{name} ')\n")
    r = _installed("run", "--trials", "40", "--jobs", "2", "--no-refine", "--quiet",
                   "--no-report", "--storage", f"sqlite:///{tmp_path / 's.db'}",
                   "--study-name", "p", "--out", str(tmp_path / "o"), cwd=work,
                   tmp_path=tmp_path)
    assert not marker.exists(), f"planted modules ran: {marker.read_text()}"
    assert r.returncode == 0, r.stderr
    assert _complete_count(tmp_path / "s.db") == 40


# ------------------------------------------------------------------ 3. runs that stop short
@pytest.mark.slow
@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_timed_out_run_says_so_and_exits_3(tmp_path: Path, jobs: str) -> None:
    """A million trials cannot finish in a second on any machine: the header claims no count
    the study lacks, the last line says it timed out with the count held, exit status 3."""
    db = tmp_path / "t.db"
    r = cli("run", "--trials", "1000000", "--timeout", "1", "--jobs", jobs, "--no-refine",
            "--quiet", "--no-report", "--storage", f"sqlite:///{db}", "--study-name", "t",
            "--out", str(tmp_path / "o"), env=dict(os.environ, HALFCAR_NO_BOUND="1",
                                                  PYTHONPATH=str(ROOT)), timeout=300)
    assert r.returncode == 3, r.stderr
    lines = r.stdout.strip().splitlines()
    header = next(ln for ln in lines if ln.startswith("study t in"))
    assert "0 of 1000000 complete trials stored" in header
    n = _complete_count(db)
    assert 0 < n < 1000000
    assert lines[-1].startswith("timed out: --timeout 1 s reached")
    assert f"holds {n} of the 1000000 complete trials asked" in lines[-1]


@pytest.mark.slow
def test_sigterm_to_the_workers_alone_is_an_interruption(tmp_path: Path) -> None:
    """SIGTERM to the workers only (not their parent): exit 130 and an "interrupted" last
    line with the count held, not exit 0 as if the study were full."""
    import signal

    from tests.helpers import wait_for_trials

    db = tmp_path / "w.db"
    proc = subprocess.Popen([PY, "-m", "halfcar_tune.cli", "run", "--trials", "1000000",
                             "--jobs", "2", "--no-refine", "--quiet", "--no-report",
                             "--storage", f"sqlite:///{db}", "--study-name", "w",
                             "--out", str(tmp_path / "o")], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=dict(os.environ, HALFCAR_NO_BOUND="1"))
    try:
        wait_for_trials(db, proc, count=50)
        kids = [int(p) for p in Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
                .read_text().split()]
        assert len(kids) >= 2  # the workers (and multiprocessing's resource tracker)
        for pid in kids:
            os.kill(pid, signal.SIGTERM)  # the resource tracker ignores it
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    n = _complete_count(db)
    assert 0 < n < 1000000
    last = out.strip().splitlines()[-1]
    assert last.startswith("interrupted:") and f"holds {n} of the 1000000" in last, out


def test_a_full_run_ends_with_done_and_status_0(tmp_path: Path) -> None:
    r = cli("run", "--trials", "30", "--no-refine", "--quiet", "--no-report",
            "--storage", f"sqlite:///{tmp_path / 'd.db'}", "--study-name", "d",
            "--out", str(tmp_path / "o"), env=dict(os.environ, HALFCAR_NO_BOUND="1",
                                                  PYTHONPATH=str(ROOT)), timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert "0 of 30 complete trials stored" in next(ln for ln in lines if ln.startswith("study"))
    assert lines[-1] == "done: the study holds 30 of the 30 complete trials asked"
    r = cli("run", "--trials", "30", "--no-refine", "--quiet", "--no-report",
            "--storage", f"sqlite:///{tmp_path / 'd.db'}", "--study-name", "d",
            "--out", str(tmp_path / "o"), env=dict(os.environ, HALFCAR_NO_BOUND="1",
                                                  PYTHONPATH=str(ROOT)), timeout=300)
    assert r.returncode == 0 and "30 of 30 complete trials stored" in r.stdout


# ------------------------------------------------------------------ 7. warm start with workers
@pytest.mark.slow
@pytest.mark.parametrize("jobs", ["2", "3"])
def test_every_study_holds_the_21_warm_start_trials_whatever_jobs(tmp_path: Path,
                                                                  jobs: str) -> None:
    from halfcar_tune.study.store.opening import load_existing_study

    url = f"sqlite:///{tmp_path / 'ws.db'}"
    r = cli("run", "--trials", "200", "--jobs", jobs, "--no-refine", "--quiet", "--no-report",
            "--storage", url, "--study-name", "ws", "--out", str(tmp_path / "o"),
            env=dict(os.environ, HALFCAR_NO_BOUND="1", PYTHONPATH=str(ROOT)), timeout=300)
    assert r.returncode == 0, r.stderr
    trials = load_existing_study("ws", url).get_trials(deepcopy=False)
    labels = [t.user_attrs["warm_start"] for t in trials if "warm_start" in t.user_attrs]
    assert len(labels) == len(set(labels)) == 21
    assert "paper Table 5" in labels
    assert sum(t.state.name == "COMPLETE" for t in trials) == 200


def _config(tmp_path: Path, trials: int, **kw: object) -> object:
    from halfcar_tune.model.scenario import load_scenario
    from halfcar_tune.study.problem.config import SearchConfig

    s = load_scenario("paper")
    return SearchConfig(scenario=s, method="adm", mode="pareto", comfort="raw",
                        study_name="u", storage=f"sqlite:///{tmp_path / 'u.db'}", seed=0,
                        sampler="auto", trials=trials,
                        bounds={n: (lo, hi) for n, lo, hi in s.search_bounds},
                        **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("index", [1, 2])
def test_the_first_worker_to_start_writes_the_warm_start_whatever_its_number(
        tmp_path: Path, index: int) -> None:
    """A worker other than number 0 that starts first (and fills the study before worker 0
    writes a trial) still leaves the 21 warm-start trials in it."""
    from halfcar_tune.study.engine.worker import StopFlag, Worker

    config = _config(tmp_path, 60, jobs=3, refine=False)
    Worker(config, index, StopFlag()).run()  # type: ignore[arg-type]
    w0 = Worker(config, 0, StopFlag())  # type: ignore[arg-type]
    w0.run()
    trials = w0.study.get_trials(deepcopy=False)
    labels = [t.user_attrs["warm_start"] for t in trials if "warm_start" in t.user_attrs]
    assert len(labels) == len(set(labels)) == 21
    assert sum(t.state.name == "COMPLETE" for t in trials) == 60


# ------------------------------------------------------------------ 6. refinement claims
def _dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


@pytest.fixture
def claimer(tmp_path: Path) -> object:
    from halfcar_tune.study.engine.worker import StopFlag, Worker

    return Worker(_config(tmp_path, 40, jobs=1, refine=True), 0, StopFlag())  # type: ignore[arg-type]


def test_a_claim_of_another_machine_with_the_same_hostname_holds(claimer: object) -> None:
    """Another machine called as this one, whose claiming pid is not alive here: its claim
    is live within the lease (it was taken as lapsed, and the task solved twice)."""
    import socket
    import time

    w = claimer
    dead = _dead_pid()
    now = time.time()
    other = {"worker": f"{socket.gethostname()}:{dead}:0:0123456789abcdef", "pid": dead,
             "machine": "another-boot/pid:[4026531836]", "time": now - 1}
    assert w._claim_live(other, now)  # type: ignore[attr-defined]
    old_format = {"worker": f"{socket.gethostname()}:{dead}:0", "time": now - 1}
    assert w._claim_live(old_format, now)  # type: ignore[attr-defined]


def test_a_claim_of_a_dead_process_of_this_machine_lapses_at_once(claimer: object) -> None:
    import time

    from halfcar_tune.study.engine import worker

    w = claimer
    now = time.time()
    mine = w._claim_record(now)  # type: ignore[attr-defined]
    assert w._claim_live(mine, now)  # type: ignore[attr-defined]
    if worker.MACHINE is not None:
        dead = _dead_pid()
        assert not w._claim_live({**mine, "pid": dead, "owner": "gone"}, now)  # type: ignore[attr-defined]


@pytest.mark.parametrize("offset", [3600.0, 1e9, -130.0])
def test_a_claim_dated_in_the_future_or_past_its_lease_is_ignored(claimer: object,
                                                                 offset: float) -> None:
    import time

    w = claimer
    now = time.time()
    claim = {"worker": "elsewhere:1:0:feed", "pid": 1, "machine": "another", "time": now + offset}
    assert not w._claim_live(claim, now)  # type: ignore[attr-defined]
    for bad in ("abc", None, float("nan"), [1, 2]):
        assert not w._claim_live({**claim, "time": bad}, now)  # type: ignore[attr-defined]


def test_a_future_claim_does_not_block_its_task(claimer: object) -> None:
    """A refinement task whose claim is dated a day ahead is claimed and solved."""
    import time

    from halfcar_tune.study.engine.refine import plan_tasks

    w = claimer
    w._start()  # type: ignore[attr-defined]
    study = w.study  # type: ignore[attr-defined]
    trials = study.get_trials(deepcopy=False)
    first = next(iter(plan_tasks(w._planning(trials), "pareto",  # type: ignore[attr-defined]
                                 feasible=w._is_feasible)))  # type: ignore[attr-defined]
    study.set_user_attr(f"refine:{first.key}",
                        {"worker": "elsewhere:1:0", "time": time.time() + 86400})
    task = w._claim()  # type: ignore[attr-defined]
    assert task is not None and task.key == first.key


def test_two_workers_of_one_process_and_number_have_distinct_identities(
        tmp_path: Path) -> None:
    from halfcar_tune.study.engine.worker import StopFlag, Worker

    config = _config(tmp_path, 40, jobs=1)
    a, b = (Worker(config, 0, StopFlag()) for _ in range(2))  # type: ignore[arg-type]
    assert a.worker_id != b.worker_id


# ------------------------------------------------------------------ 8. a stale journal lock
@pytest.mark.slow
def test_a_journal_lock_left_by_a_killed_writer_is_removed_at_once(tmp_path: Path) -> None:
    """kill -9 of a writer holding the journal's lock leaves ``FILE.lock``; the next run
    removes it as soon as it finds it (it waited for Optuna's 30 s grace period)."""
    from halfcar_tune.study.engine.search import tune

    path = tmp_path / "j.journal"
    url = f"journal:{path}"
    tune(5, storage=url, study_name="j", refine=False)
    holder = ("import os, sys\nfrom pathlib import Path\n"
              "from halfcar_tune.study.store._journal import CheckedJournalBackend\n"
              "CheckedJournalBackend(Path(sys.argv[1]))._append_lock.acquire()\n"
              "os.kill(os.getpid(), 9)\n")
    killed = subprocess.run([PY, "-c", holder, str(path)], cwd=ROOT, timeout=120)
    assert killed.returncode == -9
    lock = Path(f"{path}.lock")
    assert os.path.lexists(lock)
    r = cli("run", "--trials", "30", "--no-refine", "--quiet", "--no-report", "--storage", url,
            "--study-name", "j", "--out", str(tmp_path / "o"),
            env=dict(os.environ, HALFCAR_NO_BOUND="1", PYTHONPATH=str(ROOT)), timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"removed the lock {lock} of a writer that died" in r.stderr
    assert "Forcibly releasing" not in r.stderr and "taking longer" not in r.stderr
    assert not os.path.lexists(lock)
    from halfcar_tune.study.store.opening import load_existing_study

    study = load_existing_study("j", url)
    assert sum(t.state.name == "COMPLETE" for t in study.get_trials(deepcopy=False)) == 30


# ------------------------------------------------------------------ 10. storages and inputs
def _one_line_error(r: subprocess.CompletedProcess[str], match: str) -> None:
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert match in r.stderr, r.stderr


@pytest.mark.parametrize("command", ["run", "export"])
def test_a_device_as_sqlite_storage_is_refused_leaving_nothing(command: str,
                                                               tmp_path: Path) -> None:
    assert not os.path.lexists("/dev/null.budget-lock")
    extra = ["--trials", "5", "--no-report"] if command == "run" else ["--study-name", "x"]
    r = cli(command, *extra, "--storage", "sqlite:////dev/null", "--out", str(tmp_path / "o"),
            timeout=120)
    _one_line_error(r, "/dev/null is not a regular file")
    assert not os.path.lexists("/dev/null.budget-lock")
    assert not os.path.lexists("/dev/null-journal")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", ["run", "export"])
def test_a_text_file_as_sqlite_storage_is_one_line_naming_it(command: str,
                                                             tmp_path: Path) -> None:
    text = tmp_path / "notes.db"
    text.write_text("my notes, not a database\n")
    extra = ["--trials", "5", "--no-report"] if command == "run" else ["--study-name", "x"]
    r = cli(command, *extra, "--storage", f"sqlite:///{text}", "--out", str(tmp_path / "o"),
            timeout=120)
    _one_line_error(r, f"{text} is not an SQLite database")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.db"]
    assert text.read_text() == "my notes, not a database\n"


def test_the_dashboard_refuses_a_missing_database(tmp_path: Path) -> None:
    pytest.importorskip("optuna_dashboard")
    db = tmp_path / "no" / "such" / "h.db"
    r = cli("dashboard", "--storage", f"sqlite:///{db}", "--port", "1", timeout=120)
    _one_line_error(r, f"{db} does not exist")
    assert list(tmp_path.iterdir()) == []


def test_jobs_has_an_upper_bound(tmp_path: Path) -> None:
    from halfcar_tune.study.problem.config import MAX_JOBS

    assert 4 <= MAX_JOBS <= 64
    r = cli("run", "--jobs", str(MAX_JOBS + 1), "--trials", "5", "--storage",
            f"sqlite:///{tmp_path / 'j.db'}", "--out", str(tmp_path / "o"), timeout=120)
    _one_line_error(r, f"--jobs {MAX_JOBS + 1}: at most {MAX_JOBS} worker processes")
    assert list(tmp_path.iterdir()) == []


def test_a_scenario_file_above_1_mib_is_refused_before_it_is_read(tmp_path: Path) -> None:
    big = tmp_path / "big.toml"
    with open(big, "wb") as f:
        f.truncate(2 << 30)  # 2 GiB, sparse: reading it whole took 4.2 GB of memory
    r = cli("evaluate", "--scenario", str(big), timeout=120)
    _one_line_error(r, "more than a scenario file may hold (1048576 bytes)")
