"""Section 9: the search against its peers (pymoo, Optuna) on the same problem."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

PEERS_TARGET = 0.99
"""Time to quality: until the front reaches this fraction of the best known front's
hypervolume (the pooled fronts of every run of the section)."""


class _Record:
    """What one search evaluated, in order: per evaluated batch its process CPU and wall time
    since the start [s], objectives and feasibility; the rows up to a budget, and when the
    front first reached a hypervolume."""

    def __init__(self) -> None:
        self.cpu0 = time.process_time()
        self.wall0 = time.perf_counter()
        self.cpu: list[float] = []
        self.wall: list[float] = []
        self.F: list[np.ndarray] = []
        self.ok: list[np.ndarray] = []

    def add(self, F: np.ndarray, feasible: np.ndarray) -> None:
        n = len(F)
        self.cpu += [time.process_time() - self.cpu0] * n
        self.wall += [time.perf_counter() - self.wall0] * n
        self.F.append(np.asarray(F, dtype=float).reshape(n, 3))
        self.ok.append(np.asarray(feasible, dtype=bool).reshape(n))

    def arrays(self, evaluations: int | None = None, cpu: float | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(F, feasible, cpu, wall)`` of the first ``evaluations`` rows, or of the rows
        evaluated within ``cpu`` seconds (all rows by default)."""
        F = np.vstack(self.F) if self.F else np.zeros((0, 3))
        ok = np.concatenate(self.ok) if self.ok else np.zeros(0, bool)
        c, w = np.asarray(self.cpu), np.asarray(self.wall)
        n = len(F)
        if evaluations is not None:
            n = min(n, evaluations)
        if cpu is not None:
            n = min(n, int(np.searchsorted(c, cpu, side="right")))
        return F[:n], ok[:n], c[:n], w[:n]

    def front(self, **budget: float) -> np.ndarray:
        """The feasible non-dominated points within the budget."""
        from halfcar_tune.study.problem.front import pareto_mask

        F, ok, _, _ = self.arrays(**budget)  # type: ignore[arg-type]
        P = F[ok]
        return P[pareto_mask(P)] if len(P) else P

    def reached(self, target: float, **budget: float) -> tuple[float, float] | None:
        """``(cpu, wall)`` [s] when the hypervolume of the feasible points evaluated so far
        first reached ``target`` within the budget, or None (bisection on the rows: the
        hypervolume of a growing set only grows)."""
        from halfcar_tune.study.problem.front import hypervolume

        F, ok, c, w = self.arrays(**budget)  # type: ignore[arg-type]

        def hv(k: int) -> float:
            return hypervolume(F[:k][ok[:k]])

        if len(F) == 0 or hv(len(F)) < target:
            return None
        lo, hi = 0, len(F)  # hv(lo) < target <= hv(hi)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (lo, mid) if hv(mid) >= target else (mid, hi)
        return float(c[hi - 1]), float(w[hi - 1])


def _peers_project(seed: int, trials: int, tmp: object) -> tuple[_Record, int]:
    """The shipped search (``run --trials N``: warm start, NSGA-II, refinement) in this
    process, on SQLite, with one worker: what ``run`` does after start-up. Its record (one
    row per stored trial, stamped when the trial is written) and its design evaluations in
    all (the study's ``design evaluations in all``: refinements' inner evaluations too)."""
    from pathlib import Path

    import optuna

    from halfcar_tune.model.scenario import load_scenario
    from halfcar_tune.study.engine.worker import StopFlag, Worker
    from halfcar_tune.study.problem.config import SearchConfig
    from halfcar_tune.study.problem.front import FrontQuality, is_feasible
    from halfcar_tune.study.store.opening import open_or_create_study

    assert isinstance(tmp, Path)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    name = f"peers-{seed}-{time.monotonic_ns()}"
    config = SearchConfig(scenario=load_scenario("paper"), study_name=name, seed=seed,
                          storage=f"sqlite:///{tmp / name}.db", trials=trials)
    rec = _Record()
    opened = open_or_create_study(config)

    def on_trial(t: optuna.trial.FrozenTrial, complete: int) -> None:
        if t.state.name == "COMPLETE":
            rec.add(np.array([t.values]), np.array([is_feasible(t)]))

    Worker(config, 0, StopFlag(), opened).run(on_trial)
    return rec, FrontQuality.of(opened[0]).evaluations


class _CpuTermination:
    """pymoo termination after ``seconds`` of this process's CPU since its creation."""

    def __new__(cls, seconds: float) -> object:
        from pymoo.core.termination import Termination

        class CpuTermination(Termination):
            def __init__(self) -> None:
                super().__init__()
                self.start = time.process_time()

            def _update(self, algorithm: object) -> float:
                return (time.process_time() - self.start) / seconds

        return CpuTermination()


def _peers_pymoo(kind: str, seed: int, *, evaluations: int | None = None,
                 cpu: float | None = None) -> _Record:
    """pymoo's ``kind`` (``sms``: SMS-EMOA, ``nsga2``: NSGA-II; defaults, population 100) on
    :func:`halfcar_tune.problem` (batched evaluation per population, the Table 3 limits as
    its constraints), stopped after ``evaluations`` designs or ``cpu`` seconds."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.algorithms.moo.sms import SMSEMOA
    from pymoo.optimize import minimize

    import halfcar_tune

    prob = halfcar_tune.problem()
    rec = _Record()
    inner = prob.evaluate

    def evaluate(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        F, G = inner(X)
        rec.add(F, np.all(G <= 0, axis=1))
        return F, G

    prob.evaluate = evaluate  # type: ignore[method-assign]
    algorithm = SMSEMOA(pop_size=100) if kind == "sms" else NSGA2(pop_size=100)
    termination = (("n_eval", evaluations) if evaluations is not None
                   else _CpuTermination(float(cpu or 0.0)))
    minimize(prob.to_pymoo(), algorithm, termination, seed=seed, verbose=False)
    return rec


def _peers_optuna(seed: int, *, evaluations: int | None = None, cpu: float | None = None
                  ) -> _Record:
    """Optuna's NSGAIISampler (defaults: population 50, uniform crossover) with the Table 3
    limits as its constraints (``trial.set_constraint``, as the project's), in memory, asked
    a generation at a time and evaluated as one batch (``evaluate_weights``); a design with
    none is a FAIL trial."""
    import optuna

    import halfcar_tune
    from halfcar_tune.model.scenario import TABLE3_VARIABLES

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    prob = halfcar_tune.problem()
    rec = _Record()
    sampler = optuna.samplers.NSGAIISampler(seed=seed)
    study = optuna.create_study(directions=["minimize"] * 3, sampler=sampler)
    pop, done = 50, 0
    t0 = time.process_time()
    while (done < evaluations) if evaluations is not None else (
            time.process_time() - t0 < float(cpu or 0.0)):
        k = pop if evaluations is None else min(pop, evaluations - done)
        trials = [study.ask(prob.distributions) for _ in range(k)]
        F, G = prob.evaluate_weights(np.array([[t.params[f"w_{n}"] for n in TABLE3_VARIABLES]
                                               for t in trials]))
        rec.add(F, np.all(G <= 0, axis=1))
        for t, f, g in zip(trials, F, G, strict=True):
            if not np.all(np.isfinite(f)):
                study.tell(t, state=optuna.trial.TrialState.FAIL)
                continue
            for name, value in zip(prob.constraint_names, g.tolist(), strict=True):
                t.set_constraint(name, value)
            study.tell(t, f.tolist())
        done += k
    return rec


def bench_peers() -> None:
    """The project's search against well-known optimisers on the same problem
    (:func:`halfcar_tune.problem`: objectives, Table 3 constraints, search box), in the
    same run: pymoo's SMS-EMOA and NSGA-II and Optuna's NSGAIISampler, each at the
    project's design-evaluation count and at its CPU time (same seed), hypervolume of the
    feasible points at (1, 1, 1), best feasible comfort over the LMI bound, and the time to
    0.99 of the best known front (the pooled fronts of every run here).

    ``HALFCAR_BENCH_PEERS_SEEDS`` (default 5) and ``HALFCAR_BENCH_PEERS_TRIALS`` (default
    200) make a shorter run for development."""
    import os
    import tempfile
    import warnings
    from functools import partial
    from pathlib import Path

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.study.problem.front import hypervolume
    from halfcar_tune.study.yardsticks.yardstick import bound_result

    try:
        from pymoo.config import Config
    except ImportError:
        print("9. peers: not measured (pymoo is not installed: pip install -e '.[dev]')")
        return
    Config.warnings["not_compiled"] = False
    seeds = range(int(os.environ.get("HALFCAR_BENCH_PEERS_SEEDS", "5")))
    trials = int(os.environ.get("HALFCAR_BENCH_PEERS_TRIALS", "200"))
    print(f"9. the search against its peers (default scenario, {trials} trials, seeds "
          f"0-{len(seeds) - 1}; the same problem: halfcar_tune.problem())")
    bound = bound_result(prepare("paper")).comfort
    tmp = Path(tempfile.mkdtemp(prefix="halfcar-peers-"))
    _peers_project(0, 30, tmp)  # warm the imports and caches the first timed run would pay
    _peers_pymoo("sms", 0, evaluations=200)
    _peers_optuna(0, evaluations=100)
    runs: dict[str, list[tuple[_Record, dict[str, float]]]] = {}
    project_label = f"halfcar-tune run --trials {trials}"
    project_evals: list[int] = []
    for seed in seeds:
        t0 = time.process_time()
        rec, evaluations = _peers_project(seed, trials, tmp)
        cpu = time.process_time() - t0
        runs.setdefault(project_label, []).append((rec, {}))
        project_evals.append(evaluations)
        count = {"evaluations": evaluations}
        within = {"cpu": cpu}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            peers: tuple[tuple[str, Callable[..., _Record]], ...] = (
                ("pymoo SMS-EMOA", partial(_peers_pymoo, "sms", seed)),
                ("pymoo NSGA-II", partial(_peers_pymoo, "nsga2", seed)),
                ("Optuna NSGAIISampler", partial(_peers_optuna, seed)))
            for label, fn in peers:
                runs.setdefault(f"{label}, project's evaluations", []).append(
                    (fn(evaluations=evaluations), count))
                runs.setdefault(f"{label}, project's CPU", []).append((fn(cpu=cpu), within))
        print(f"   seed {seed}: project {evaluations} design evaluations, {cpu:.2f} s CPU")
    fronts = [rec.front(**budget) for rs in runs.values() for rec, budget in rs]
    best = hypervolume(np.vstack(fronts))
    target = PEERS_TARGET * best
    project = runs[project_label]
    hv_project = [hypervolume(rec.front()) for rec, _ in project]
    cpu_project = [rec.arrays()[2][-1] for rec, _ in project]
    print(f"   best known front (pooled, {sum(len(f) for f in fronts)} points): HV {best:.4f}; "
          f"LMI comfort bound {bound:.5f}")
    head = (f"   {'method':44s} {'HV mean':>8s} {'worst':>7s} {'/proj':>6s} {'min':>6s} "
            f"{'max':>6s} {'comfort/bound':>13s} {'worst':>6s} {'evals':>7s} {'CPU/proj':>8s} "
            f"{'to 0.99 best: CPU s (wall s), seeds':>36s}")
    print(head)
    ratios: dict[str, list[float]] = {}
    for label, rs in runs.items():
        hv, ratio, comfort, evals, cpus, reached = [], [], [], [], [], []
        for k, (rec, budget) in enumerate(rs):
            F, ok, c, _ = rec.arrays(**budget)  # type: ignore[arg-type]
            hv.append(hypervolume(F[ok]))
            ratio.append(hv[-1] / hv_project[k])
            comfort.append(F[ok, 0].min() / bound if ok.any() else np.inf)
            evals.append(len(F))
            cpus.append(c[-1] / cpu_project[k])
            r = rec.reached(target, **budget)
            if r is not None:
                reached.append(r)
        when = (f"{np.mean([r[0] for r in reached]):.2f} ({np.mean([r[1] for r in reached]):.2f})"
                f" {len(reached)}/{len(rs)}" if reached else f"not reached 0/{len(rs)}")
        if label == project_label:  # one row per stored trial: count the refinements'
            evals = project_evals    # inner evaluations too
        print(f"   {label:44s} {np.mean(hv):8.4f} {min(hv):7.4f} {np.mean(ratio):6.3f} "
              f"{min(ratio):6.3f} {max(ratio):6.3f} {np.mean(comfort):13.3f} "
              f"{max(comfort):6.3f} {np.mean(evals):7.0f} {np.mean(cpus):8.2f} {when:>36s}")
        ratios[label] = ratio
    print(f"   HV: feasible points at (1, 1, 1); /proj: per seed over the project's (mean, min, "
          f"max); CPU: this process's, start-up excluded; to 0.99 best: mean over the seeds "
          f"that reached {PEERS_TARGET} x {best:.4f} within their budget")
    for budget in ("project's evaluations", "project's CPU"):
        r = np.array(ratios[f"pymoo SMS-EMOA, {budget}"])
        print(f"   the project over SMS-EMOA at the {budget}: HV {np.mean(1 / r):.3f} x in the "
              f"mean, {np.min(1 / r):.3f} x in its worst seed (targets 1.01 and 1.00)")
