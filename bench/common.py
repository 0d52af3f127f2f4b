"""What several benchmark families share: the timing helpers and the CLI's wall
time, and the 20,000-evaluation reference front (sections 5, 8 and 13)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np


def median_time(fn: Callable[[], object], *, repeat: int = 15, number: int = 100) -> float:
    """Median over ``repeat`` batches of the mean time of ``number`` calls [s]."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def paired_medians(fn_a: Callable[[], object], fn_b: Callable[[], object], *,
                   calls: int = 500) -> tuple[float, float]:
    """Median single-call times [s] of two functions called in alternation, each first in
    every other pair, so that both see the same machine and the same cache state."""
    fn_a()
    fn_b()
    times_a, times_b = [], []
    for i in range(calls):
        first, second = (fn_a, fn_b) if i % 2 else (fn_b, fn_a)
        t0 = time.perf_counter()
        first()
        t1 = time.perf_counter()
        second()
        t2 = time.perf_counter()
        ta, tb = (t1 - t0, t2 - t1) if i % 2 else (t2 - t1, t1 - t0)
        times_a.append(ta)
        times_b.append(tb)
    return statistics.median(times_a), statistics.median(times_b)


def interleaved_medians(fns: dict[str, Callable[[], object]], *, rounds: int = 40,
                        block: dict[str, int] | None = None) -> dict[str, float]:
    """Median single-call times [s] of functions measured in turn: each round calls every
    function ``block[name]`` times in a row (20 by default), timing each call, so that each
    runs with its own data in cache, as in a loop, and all see the same machine load."""
    block = block or {}
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    names = list(fns)
    for i in range(rounds):
        for name in names if i % 2 else names[::-1]:
            fn, t = fns[name], times[name]
            for _ in range(block.get(name, 20)):
                t0 = time.perf_counter()
                fn()
                t.append(time.perf_counter() - t0)
    return {name: statistics.median(t) for name, t in times.items()}


def _run_cli(args: list[str]) -> float:
    """Wall time of one CLI command. ``HALFCAR_NO_BOUND``: the run does not start the
    once-per-scenario LMI bound in a second process (section 4 measures that)."""
    import os
    import subprocess
    import sys

    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "halfcar_tune.cli", *args], check=True,
                   stdout=subprocess.DEVNULL, env={**os.environ, "HALFCAR_NO_BOUND": "1"})
    return time.perf_counter() - t0


def _reference_front(evaluations: int) -> np.ndarray:
    """Feasible objective vectors of in-memory NSGA-II runs (populations 50 and 200, seeds 0
    and 1, ``evaluations`` in all, no storage, no warm start, no refinement), pooled."""
    import warnings

    import optuna
    from optuna.samplers.nsgaii import SBXCrossover

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.errors import HalfcarError
    from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
    from halfcar_tune.study.problem.objectives import measure

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    plant = prepare("paper")
    pooled = []
    for pop in (50, 200):
        for seed in (0, 1):
            def objective(trial: optuna.Trial) -> tuple[float, float, float]:
                w = Weights(**{k: trial.suggest_float(f"w_{k}", 1e-3, 1e3, log=True)
                               for k in TABLE3_VARIABLES})
                try:
                    m = measure(plant, "adm", w)
                except HalfcarError:
                    raise optuna.TrialPruned() from None
                for name, c in m.constraints.items():
                    trial.set_constraint(name, c)
                return m.comfort, m.handling, m.force

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                sampler = optuna.samplers.NSGAIISampler(seed=seed, population_size=pop,
                                                        crossover=SBXCrossover())
            study = optuna.create_study(directions=["minimize"] * 3, sampler=sampler)
            study.optimize(objective, n_trials=evaluations // 4)
            pooled += [t.values for t in study.trials if t.state.name == "COMPLETE"
                       and all(c <= 0 for c in t.constraints.values())]
    return np.asarray(pooled)
