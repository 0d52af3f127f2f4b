"""Section 7: the storage."""

from __future__ import annotations

import time

import numpy as np

from .common import _run_cli


def _search_seconds(storage: str, trials: int, tmp: object) -> float:
    """Seconds one in-process worker takes to fill a new study of ``trials`` trials (the
    shipped search: warm start, NSGA-II, refinement) on ``storage`` (``memory``: Optuna's
    in-memory storage, the same worker code), start-up excluded."""
    from pathlib import Path

    import optuna

    from halfcar_tune.model.scenario import load_scenario
    from halfcar_tune.study.engine.worker import StopFlag, Worker
    from halfcar_tune.study.problem.config import SearchConfig
    from halfcar_tune.study.store.opening import open_or_create_study
    from halfcar_tune.study.store.storage import parse_storage

    assert isinstance(tmp, Path)
    name = f"s{time.monotonic_ns()}"
    url = f"sqlite:///{tmp / name}.db" if storage == "memory" else storage
    config = SearchConfig(scenario=load_scenario("paper"), study_name=name, storage=url,
                          trials=trials)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if storage == "memory":
        study = optuna.create_study(directions=config.directions, study_name=name)
        opened = (study, parse_storage(url))  # the file only names the budget lock
    else:
        opened = open_or_create_study(config)
    w = Worker(config, 0, StopFlag(), opened)
    t0 = time.perf_counter()
    w.run()
    return time.perf_counter() - t0


def _completion_rate(study: object) -> float:
    """Stored trials per second of a study while all its workers ran: trials completed from
    the moment the last worker completed its first trial to the moment the first worker
    completed its last, over that time (start-up, spawning and the end left out)."""
    import optuna

    assert isinstance(study, optuna.Study)
    times: dict[str, list[float]] = {}
    for t in study.trials:
        if t.datetime_complete is not None and "warm_start" not in t.user_attrs:
            times.setdefault(str(t.user_attrs.get("worker")), []).append(
                t.datetime_complete.timestamp())
    start = max(min(v) for v in times.values())
    end = min(max(v) for v in times.values())
    inside = sum(start < x <= end for v in times.values() for x in v)
    return inside / (end - start)


def bench_storage() -> None:
    """The storage: stored against in-memory trials, the cost per trial as the study grows,
    and stored trials per second with 1 to 8 workers on each storage."""
    import os
    import tempfile
    from pathlib import Path

    import optuna

    from halfcar_tune.study.store.opening import load_existing_study

    tmp = Path(tempfile.mkdtemp(prefix="halfcar-bench-storage-"))
    print("7. the storage (default scenario and search, seed 0)")
    wall = min(_run_cli(["run", "--trials", "200", "--storage", f"sqlite:///{tmp / f'w{i}'}.db",
                         "--quiet", "--no-report", "--out", str(tmp / f"w{i}")])
               for i in range(2))
    print(f"   run --trials 200 --no-report on SQLite, start-up included: {wall:.2f} s "
          "(best of 2; target <= 3 s)")
    mem = min(_search_seconds("memory", 200, tmp) for _ in range(2))
    sql = min(_search_seconds(f"sqlite:///{tmp / f'm{i}'}.db", 200, tmp) for i in range(2))
    print(f"   the same 200-trial search in one process, start-up excluded: SQLite {sql:.2f} s, "
          f"Optuna in-memory storage {mem:.2f} s: ratio {sql / mem:.2f} (target <= 2)")
    url = f"sqlite:///{tmp / 'big'}.db"
    wall = _run_cli(["run", "--trials", "2000", "--storage", url, "--quiet", "--no-report",
                     "--out", str(tmp / "big")])
    done = sorted(t.datetime_complete.timestamp()
                  for t in load_existing_study("paper-adm-pareto", url).trials
                  if "refine_key" not in t.user_attrs)
    gaps = np.diff(done)
    at200, at2000 = float(np.median(gaps[150:250])), float(np.median(gaps[-100:]))
    print(f"   2000 trials on SQLite: {wall:.1f} s, start-up included (target <= 10 s); per "
          f"trial {at200 * 1e3:.2f} ms around trial 200, {at2000 * 1e3:.2f} ms at the end of "
          f"the global phase: ratio {at2000 / at200:.2f} (target <= 1.5)")
    pg = os.environ.get("HALFCAR_BENCH_POSTGRES", "postgresql://postgres@127.0.0.1:5432/test")
    kinds = {"sqlite": lambda tag: f"sqlite:///{tmp / tag}.db",
             "journal": lambda tag: f"journal:{tmp / tag}.journal",
             "postgresql": lambda tag: pg}
    print("   stored trials per second (2000 trials, --no-refine, while every worker runs), "
          "by workers (--jobs):")
    print(f"   {'storage':11s}" + "".join(f"{k:>9d}" for k in (1, 2, 4, 8)) + "   2/1   4/1")
    for kind, make in kinds.items():
        rates = []
        for jobs in (1, 2, 4, 8):
            tag = f"{kind}{jobs}"
            url, name = make(tag), f"bench-{tag}-{os.getpid()}"
            try:
                _run_cli(["run", "--trials", "2000", "--jobs", str(jobs), "--no-refine",
                          "--storage", url, "--study-name", name, "--quiet", "--no-report",
                          "--out", str(tmp / tag)])
            except Exception as exc:  # a server that does not answer: say so, go on
                print(f"   {kind}: not measured ({type(exc).__name__})")
                break
            rates.append(_completion_rate(load_existing_study(name, url)))
            if kind == "postgresql":
                optuna.delete_study(study_name=name, storage=url)
        if len(rates) == 4:
            print(f"   {kind:11s}" + "".join(f"{r:9.0f}" for r in rates)
                  + f"{rates[1] / rates[0]:6.2f}{rates[2] / rates[0]:6.2f}")
    print("   targets: 2 workers on SQLite and 4 on PostgreSQL >= 1.6 x one worker "
          "(two cores)")
