"""The worker's batched writes: a batched study holds the same trials as one written trial
by trial, the budget stays exact with several workers, and batches are bounded."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest

from halfcar_tune.study.engine import worker
from halfcar_tune.study.engine.search import tune
from tests.helpers import states


def _signature(study: optuna.Study) -> list[tuple]:
    return [(t.number, t.state.name, t.params, t.values, t.constraints,
             {k: v for k, v in t.user_attrs.items() if k != "worker"})
            for t in study.trials]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 3])
def test_a_batched_study_holds_the_trials_of_an_unbatched_one(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, seed: int) -> None:
    """Same seed, one worker: batches of one trial (Optuna's write pattern) and batches of up
    to 64 (the 50 ms clock disabled) store identical trials, refinement included."""
    studies = {}
    for tag, size, seconds in (("one", 1, 0.0), ("many", 64, 1e9)):
        monkeypatch.setattr(worker, "BATCH_TRIALS", size)
        monkeypatch.setattr(worker, "BATCH_SECONDS", seconds)
        studies[tag] = tune(72, storage=f"sqlite:///{tmp_path / tag}.db", study_name="b",
                            seed=seed).study
    one, many = (_signature(studies[k]) for k in ("one", "many"))
    assert states(studies["many"]) == {"COMPLETE": 72}
    assert any("refine_key" in s[5] for s in many)
    assert many == one


def test_batches_are_bounded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every write holds at most BATCH_TRIALS trials, and the study ends exact."""
    sizes: list[int] = []
    real = worker.write_finished_trials

    def spy(study, frozens, cursor=None):  # type: ignore[no-untyped-def]
        sizes.append(len(frozens))
        return real(study, frozens, cursor)

    monkeypatch.setattr(worker, "write_finished_trials", spy)
    monkeypatch.setattr(worker, "BATCH_TRIALS", 16)
    monkeypatch.setattr(worker, "BATCH_SECONDS", 1e9)
    study = tune(50, storage=f"sqlite:///{tmp_path / 'a.db'}", study_name="a",
                 refine=False).study
    assert states(study) == {"COMPLETE": 50}
    assert sizes == [16, 5, 16, 13]  # the 21 warm-start trials are written at the start


@pytest.mark.slow
def test_the_stored_study_lags_the_search_by_a_batch_at_most(tmp_path: Path) -> None:
    """While a run searches, the trials it has finished but not yet stored (what a kill -9
    would lose) are at most a batch, BATCH_TRIALS, whatever the machine's load.

    Counted, not timed: at each of 30 looks, the stored count is set against the number of
    trials of the study (read after the run is killed) finished before the look began; the
    difference is the unstored backlog at that moment. (A bound in seconds, 50 ms, depends on
    the load: a test of a 0.3 s median lag failed at 0.32 s on a loaded machine.)"""
    import signal
    import sqlite3
    import subprocess
    import sys
    import time
    from datetime import UTC, datetime

    from tests.helpers import ROOT, wait_for_trials

    db = tmp_path / "lag.db"
    proc = subprocess.Popen([sys.executable, "-m", "halfcar_tune.cli", "run", "--trials",
                             "100000", "--no-refine", "--storage", f"sqlite:///{db}",
                             "--quiet", "--no-report", "--out", str(tmp_path / "out")],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={"HALFCAR_NO_BOUND": "1", "PATH": "/usr/bin:/bin",
                                 "PYTHONPATH": str(ROOT)})
    looks: list[tuple[datetime, int, datetime]] = []
    try:
        wait_for_trials(db, proc, count=100)
        with sqlite3.connect(db, timeout=5) as c:
            for _ in range(30):
                before = datetime.now(UTC).replace(tzinfo=None)
                n = c.execute("select count(*) from trials").fetchone()[0]
                looks.append((before, n, datetime.now(UTC).replace(tzinfo=None)))
                time.sleep(0.07)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    with sqlite3.connect(db, timeout=5) as c:
        done = sorted(datetime.fromisoformat(d) for (d,) in
                      c.execute("select datetime_complete from trials"))
    assert looks[-1][1] > looks[0][1]  # it was writing
    backlog = [sum(d <= before for d in done) - n for before, n, _ in looks]
    assert max(backlog) <= worker.BATCH_TRIALS, backlog
    seen = [sum(d <= after for d in done) - n for _, n, after in looks]
    assert min(seen) >= 0, seen  # every stored trial had finished when it was seen
