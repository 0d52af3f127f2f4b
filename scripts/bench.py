"""Benchmarks of halfcar-tune (run by ``make bench``; not a test).

Every speed is reported beside a reference measured in the same run, as a ratio, because the
machines are noisy. Sections:

1. One design evaluation (Riccati + covariance of every response), the search's inner loop:
   median time of ``evaluate_design(plant, make_design(plant, "adm"))`` and of
   ``objectives.measure`` (target 0.3 ms), measured interleaved with two references: one LAPACK
   eigen-decomposition of the 24 x 24 Hamiltonian (the floor of the computation; the 0.3 ms
   target is 2.5 of them, the issue's 0.3 ms over 0.12 ms) and python-control (``control.lqr``
   + ``control.lyap``) on the same problem; the public ``halfcar_tune.evaluate()`` (scenario
   by name) as a ratio to the same design on a prepared plant, and a time-domain simulation
   long enough to estimate every x90 within 3 % (two standard errors).
6. Robust tuning (``paper-robust``, 12 conditions): one trial's measures against the nominal
   one's (as a ratio and per condition), a stored sampled trial against a nominal one, and
   200-trial runs with and without refinement, robust against nominal.
7. The storage: a 200-trial run against the same search on Optuna's in-memory storage, the
   cost per trial as the study grows to 2000, and stored trials per second with 1, 2, 4 and 8
   workers on SQLite, the journal and PostgreSQL.
8. Sampler choice: NSGA-II, multivariate TPE, scrambled Sobol (QMC) and random sampling, each
   with the warm start and the refinement, 200 trials, seeds 0 to 4: hypervolume over the
   20,000-evaluation reference.
9. Peers: the shipped search (200 trials, in process) against pymoo's SMS-EMOA and NSGA-II and
   Optuna's NSGAIISampler on the same problem (``halfcar_tune.problem()``), each at the
   project's design-evaluation count and at its CPU time, seeds 0 to 4: hypervolume, best
   comfort over the LMI bound, and the time to 0.99 of the best known front (the pooled
   fronts of every run of the section). Needs pymoo (the dev extras).
10. Designs that survive the car: the nonlinear simulator's speed, ``run`` with and without
    the front's time-domain verification, and the best comfort that passes over the bound.
12. The robustness measures (issue 28): one trial's evaluation with the scenario's
    ``[robustness]`` limits over the same without them (paper, paper-sensors), and the
    refinement's Jacobian likewise; ``run --trials 200`` wall times are section 10's and 11's.
11. One sampled LQG evaluation on ``paper-sensors`` (issue 19: design, cached filter,
    covariance by blocks) as a ratio to one state-feedback evaluation, interleaved (target
    4), with and without the Wk filters, and the block solve against the full one.
13. The gain refinement (issue 29): 200-trial runs of ``paper``, seeds 0 to 2, with and
    without it (wall time as a ratio), their best feasible comfort over the direct-gain rung
    on the same limits (``direct``, solved from the run's best designs), the feasible
    front's hypervolume over that of 20,000 in-memory NSGA-II evaluations of the weights; a
    peer, CMA-ES (pycma) on the 24 gain entries with a penalty for the limits, at the CPU
    time of one run; and the gain solve under the whole recommended ``[robustness]`` set.
14. The export (issue 30): every front design of a 200-trial ``paper-sensors`` run exported
    as ``controller`` does: its float32 error on the verification roads (target 0.1 N).
"""

from __future__ import annotations

import argparse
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


EVALUATION_TARGET = 0.3e-3
"""Median evaluation time to reach [s] (issue 11, part 5)."""
EIGEN_FLOOR_RATIO = 2.5
"""The same target in units of one 24 x 24 eigen-decomposition (0.3 ms / 0.12 ms, both as the
issue measured them), a figure that a loaded machine slows alike."""


def bench_evaluation() -> None:
    import control

    import halfcar_tune
    from halfcar_tune.compute.evaluate import evaluate_design, make_design, prepare
    from halfcar_tune.compute.simulate import simulate
    from halfcar_tune.study.engine.objectives import measure

    plant = prepare("paper")
    weights = plant.scenario.weights
    prob = make_design(plant, "adm").problem
    assert prob is not None
    aug = plant.aug
    EE = aug.W * np.outer(aug.E, aug.E)
    # the Hamiltonian of the Riccati equation, the one decomposition the design needs
    H = np.block([[prob.A, -prob.B @ np.linalg.solve(prob.R, prob.B.T)], [-prob.Q, -prob.A.T]])

    def with_control() -> object:
        K, _, _ = control.lqr(prob.A, prob.B, prob.Q, prob.R, prob.N)
        Acl, C = aug.closed_loop(np.asarray(K))
        X = control.lyap(Acl, EE)
        return np.einsum("ij,jk,ik->i", C, X, C)

    med = interleaved_medians({
        "evaluate": lambda: evaluate_design(plant, make_design(plant, "adm")),
        "measure": lambda: measure(plant, "adm", weights),
        "eig": lambda: np.linalg.eig(H),
        "control": with_control,
    }, rounds=40, block={"control": 2})
    ours, ref, floor = med["evaluate"], med["control"], med["eig"]
    # the public call names its scenario and re-checks the file (a stat) on every call
    prepared, public = paired_medians(lambda: evaluate_design(plant, make_design(plant, "adm")),
                                      lambda: halfcar_tune.evaluate(scenario="paper"))
    d = make_design(plant, "adm")
    t0 = time.perf_counter()
    sim = simulate(plant, d, duration=1000.0, rng=np.random.default_rng(0))
    t_sim = time.perf_counter() - t0
    worst = max(sim.x90_standard_error().values())
    # two standard errors within 3 %: SE <= 1.5 %, and SE scales as 1/sqrt(duration)
    needed = 1000.0 * (worst / 0.015) ** 2
    t_needed = t_sim * (needed + sim.settle) / (1000.0 + sim.settle)
    print("1. one design evaluation (ADM, Table 5 weights, all 16 responses), 800 calls in "
          "40 rounds, interleaved with the references")
    print(f"   median evaluate_design      {ours * 1e3:8.3f} ms   (target <= "
          f"{EVALUATION_TARGET * 1e3:.1f} ms: {'met' if ours <= EVALUATION_TARGET else 'NOT met'})")
    print(f"   median objectives.measure   {med['measure'] * 1e3:8.3f} ms   (the search's call)")
    print(f"   24x24 eig (LAPACK floor)    {floor * 1e3:8.3f} ms   evaluation / eig "
          f"{ours / floor:5.2f} (target <= {EIGEN_FLOOR_RATIO}: the 0.3 ms target at this run's "
          "speed)")
    print(f"   python-control lqr+lyap     {ref * 1e3:8.3f} ms   ratio {ref / ours:5.2f}x "
          "(target >= 2x), 80 calls")
    print(f"   halfcar_tune.evaluate()     {public * 1e3:8.3f} ms   ratio "
          f"{public / prepared:5.3f}x the prepared plant's {prepared * 1e3:.3f} ms, 500 calls "
          "each (target <= 1.1x)")
    print(f"   simulation for x90 +-3 %    {t_needed:8.3f} s    ({needed:.0f} s of road; "
          f"worst SE {worst * 100:.2f} % in 1000 s) ratio {t_needed / ours:,.0f}x")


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


def bench_search() -> None:
    import tempfile
    from pathlib import Path

    from halfcar_tune.study.engine.objectives import OBJECTIVES
    from halfcar_tune.study.store.opening import load_existing_study
    from halfcar_tune.study.tables.results import pareto_frame, trials_frame

    tmp = Path(tempfile.mkdtemp(prefix="halfcar-bench-"))
    print("2. the weight search (default scenario, one worker, seed 0)")
    results = {}
    for mode in ("pareto", "penalty"):
        url = f"sqlite:///{tmp / mode}.db"
        wall = _run_cli(["run", "--trials", "200", "--mode", mode, "--storage", url,
                         "--quiet", "--no-report", "--out", str(tmp / mode)])
        df = trials_frame(load_existing_study(f"paper-adm-{mode}", url))
        base = df.iloc[0]
        feas = df[df.feasible]
        ratio = feas.comfort.min() / base.comfort
        results[mode] = (wall, ratio)
        line = (f"   {mode:8s} 200 trials: wall {wall:5.2f} s (target <= 10 s, --no-report); "
                f"best feasible "
                f"comfort / Table 5 ADM = {ratio:.3f}")
        if mode == "pareto":
            front = pareto_frame(df)
            b = base[list(OBJECTIVES)].to_numpy(dtype=float)
            pts = front[list(OBJECTIVES)].to_numpy(dtype=float)
            dominating = int(np.sum(np.all(pts < b, axis=1)))
            line += f" (target <= 0.2); Pareto front {len(front)}, dominating Table 5: " \
                    f"{dominating} (target >= 1)"
        else:
            line += " (target <= 0.1)"
        print(line)
    # reference in the same run: the same 200 trials with no storage round trips
    import optuna

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
    from halfcar_tune.study.engine.objectives import measure

    plant = prepare("paper")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    dists = {f"w_{n}": optuna.distributions.FloatDistribution(1e-3, 1e3, log=True)
             for n in TABLE3_VARIABLES}
    t0 = time.perf_counter()
    st = optuna.create_study(directions=["minimize"] * 3,
                             sampler=optuna.samplers.NSGAIISampler(seed=0, population_size=50))
    for _ in range(200):
        t = st.ask(dists)
        m = measure(plant, "adm", Weights(**{n: t.params[f"w_{n}"] for n in TABLE3_VARIABLES}))
        st.tell(t, m.values("pareto"))
    mem = time.perf_counter() - t0
    print(f"   reference: 200 NSGA-II trials in memory, no storage: {mem:.2f} s; "
          f"the stored run takes {results['pareto'][0] / mem:.1f}x that, start-up included")
    # NSGA-II per-trial cost when the study holds 2000 trials against 200: the median
    # interval between completions (stored timestamps) around each size, in one run
    url = f"sqlite:///{tmp / 'nsga2000'}.db"
    wall = _run_cli(["run", "--trials", "2000", "--sampler", "nsga2", "--storage", url,
                     "--quiet", "--no-report", "--out", str(tmp / "nsga2000")])
    done = sorted(t.datetime_complete.timestamp()
                  for t in load_existing_study("paper-adm-pareto", url).trials
                  if "refine_key" not in t.user_attrs)  # the global phase: 1960 trials
    gaps = np.diff(done)
    at200, at2000 = float(np.median(gaps[150:250])), float(np.median(gaps[-100:]))
    print(f"   nsga2, 2000 trials in {wall:.1f} s: per trial {at200 * 1e3:.1f} ms around trial "
          f"200, {at2000 * 1e3:.1f} ms at the end of the global phase (trial 1960): ratio "
          f"{at2000 / at200:.2f} (target <= 2)")


def bench_report() -> None:
    import tempfile
    from pathlib import Path

    tmp = Path(tempfile.mkdtemp(prefix="halfcar-bench-report-"))
    print("3. the study report (halfcar-tune report, start-up included)")
    for n in (200, 2000):
        url = f"sqlite:///{tmp / f's{n}'}.db"
        _run_cli(["run", "--trials", str(n), "--storage", url, "--quiet", "--no-report",
                  "--out", str(tmp / f"csv{n}")])
        wall = _run_cli(["report", "--study-name", "paper-adm-pareto", "--storage", url,
                         "--out", str(tmp / f"report{n}")])
        print(f"   report of a {n:4d}-trial study: {wall:5.2f} s (target <= 15 s)")


def bench_bound() -> None:
    print("4. the LMI yardstick (default scenario)")
    t0 = time.perf_counter()
    from halfcar_tune.compute.evaluate import make_design, prepare
    from halfcar_tune.compute.lmi import comfort_bound, h2_crosscheck

    plant = prepare("paper")
    for m in ("cm", "adm"):
        r = h2_crosscheck(plant, make_design(plant, m))
        print(f"   H2 SDP vs Riccati, Table 5 {m.upper()}: {r.status}, gain rel diff "
              f"{r.gain_rel_diff:.2e} (target 1e-3), cost rel diff {r.cost_rel_diff:.2e} "
              "(target 1e-5)")
    b = comfort_bound(plant)
    print(f"   comfort bound {b.comfort:.5g} ({b.status}); its own gain recomputed reaches "
          f"{b.achieved_comfort:.5g}; {time.perf_counter() - t0:.1f} s including imports")


def _reference_front(evaluations: int) -> np.ndarray:
    """Feasible objective vectors of in-memory NSGA-II runs (populations 50 and 200, seeds 0
    and 1, ``evaluations`` in all, no storage, no warm start, no refinement), pooled."""
    import warnings

    import optuna
    from optuna.samplers.nsgaii import SBXCrossover

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.errors import HalfcarError
    from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
    from halfcar_tune.study.engine.objectives import measure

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


def _greedy_subset_hypervolume(points: np.ndarray, sizes: tuple[int, ...]) -> dict[int, float]:
    """Hypervolume of the best ``k``-point subsets of ``points``' front, chosen greedily
    (each point the one that adds most; lazily, since what a point adds only shrinks as the
    subset grows), for each ``k`` in ``sizes``: what ``k`` points on that front can reach."""
    import heapq

    from halfcar_tune.study.engine.front import hypervolume, pareto_mask

    front = points[pareto_mask(points)]
    heap = [(-hypervolume(front[i:i + 1]), i) for i in range(len(front))]
    heapq.heapify(heap)
    chosen: list[int] = []
    total, out = 0.0, {}
    while heap and len(chosen) < max(sizes):
        _, i = heapq.heappop(heap)
        gain = hypervolume(front[[*chosen, i]]) - total
        if heap and gain < -heap[0][0]:
            heapq.heappush(heap, (-gain, i))
            continue
        chosen.append(i)
        total += gain
        if len(chosen) in sizes:
            out[len(chosen)] = total
    return out


def bench_quality() -> None:
    """Search quality against references computed in this run: the hypervolume of the main
    job's feasible front over that of 20,000 in-memory NSGA-II evaluations, and its best
    comfort over the LMI bound, for seeds 0 to 4."""
    import tempfile
    from pathlib import Path

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.study.engine.front import hypervolume, pareto_mask
    from halfcar_tune.study.store.opening import load_existing_study
    from halfcar_tune.study.yardsticks.yardstick import bound_result

    print("5. search quality (default scenario, 200 trials, seeds 0 to 4)")
    t0 = time.perf_counter()
    ref = _reference_front(20_000)
    hv_ref = hypervolume(ref)
    print(f"   reference: 20,000 in-memory NSGA-II evaluations, hypervolume {hv_ref:.4f}, "
          f"best comfort {ref[:, 0].min():.4f} ({time.perf_counter() - t0:.0f} s)")
    subsets = _greedy_subset_hypervolume(ref, (25, 50, 200))
    print(f"   the reference front's {int(pareto_mask(ref).sum())} points; its best 25, 50 and "
          "200 (greedy): HV / ref " + ", ".join(f"{subsets[k] / hv_ref:.4f}" for k in (25, 50, 200))
          + " (what a 200-trial front on it can reach)")
    bound = bound_result(prepare("paper")).comfort
    tmp = Path(tempfile.mkdtemp(prefix="halfcar-quality-"))
    print(f"   {'seed':>4} {'mode':8} {'wall s':>7} {'HV / ref':>9} {'comfort / bound':>16} "
          f"{'(front + ref) / ref':>20}")
    for seed in range(5):
        for mode in ("pareto", "penalty"):
            url = f"sqlite:///{tmp / f'{mode}-{seed}'}.db"
            wall = _run_cli(["run", "--trials", "200", "--mode", mode, "--seed", str(seed),
                             "--storage", url, "--quiet", "--no-report", "--out",
                             str(tmp / f"{mode}-{seed}")])
            study = load_existing_study(f"paper-adm-{mode}", url)
            feas = [t for t in study.trials if t.state.name == "COMPLETE"
                    and all(v <= 0 for v in t.constraints.values())]
            union = ""
            if mode == "pareto":
                comfort = min(t.values[0] for t in feas)
                hv = f"{hypervolume([t.values for t in feas]) / hv_ref:9.3f}"
                both = np.vstack([ref, [t.values for t in feas]])
                union = f"{hypervolume(both) / hv_ref:20.5f}"
            else:
                comfort = min(t.user_attrs["objectives"]["comfort"] for t in feas)
                hv = f"{'':>9}"
            print(f"   {seed:4d} {mode:8} {wall:7.2f} {hv} {comfort / bound:16.3f} {union}")
    print("   targets: HV / ref >= 1.00 (pareto), comfort / bound <= 1.07 (pareto) and "
          "<= 1.065 (penalty), wall <= 10 s; (front + ref) / ref: how much the front adds "
          "beyond the reference's")


def _search_seconds(storage: str, trials: int, tmp: object) -> float:
    """Seconds one in-process worker takes to fill a new study of ``trials`` trials (the
    shipped search: warm start, NSGA-II, refinement) on ``storage`` (``memory``: Optuna's
    in-memory storage, the same worker code), start-up excluded."""
    from pathlib import Path

    import optuna

    from halfcar_tune.model.scenario import load_scenario
    from halfcar_tune.study.engine.config import SearchConfig
    from halfcar_tune.study.engine.worker import StopFlag, Worker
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


def _completion_gaps(study_name: str, url: str, *, sampled: bool = True) -> np.ndarray:
    """Intervals between the stored completion times of a study's trials [s] (sampled
    trials only: refinements are many evaluations each)."""
    from halfcar_tune.study.store.opening import load_existing_study

    done = sorted(t.datetime_complete.timestamp()
                  for t in load_existing_study(study_name, url).trials
                  if t.datetime_complete is not None
                  and not (sampled and "refine_key" in t.user_attrs))
    return np.diff(done)


def bench_robust() -> None:
    """Robust tuning (issue 8) against the nominal search, in the same run."""
    import tempfile
    from pathlib import Path

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.compute.robust import prepare_robust
    from halfcar_tune.model.scenario import Weights
    from halfcar_tune.study.engine.objectives import measure

    print("6. robust tuning over operating conditions (paper-robust, 12 conditions)")
    nominal = prepare("paper")
    robust = prepare("paper-robust")
    k = len(prepare_robust(robust))
    w = Weights(x=3.0, f1=0.3)
    t_nom, t_rob = paired_medians(lambda: measure(nominal, "adm", w),
                                  lambda: measure(robust, "adm", w))
    print(f"   one trial's design and measures: nominal {t_nom * 1e3:.3f} ms, robust "
          f"{t_rob * 1e3:.3f} ms: ratio {t_rob / t_nom:.2f} = {t_rob / t_nom / k:.2f} k "
          f"(k = {k}; target <= 1 k)")
    tmp = Path(tempfile.mkdtemp(prefix="halfcar-bench-robust-"))
    walls: dict[tuple[str, bool], float] = {}
    gaps: dict[str, float] = {}
    for scenario in ("paper", "paper-robust"):
        for refine in (False, True):
            url = f"sqlite:///{tmp / scenario}-{refine}.db"
            walls[scenario, refine] = _run_cli(
                ["run", "--scenario", scenario, "--trials", "200", "--storage", url,
                 "--quiet", "--no-report", "--out", str(tmp / f"{scenario}-{refine}"),
                 "--refine" if refine else "--no-refine"])
            if not refine:
                gaps[scenario] = float(np.median(
                    _completion_gaps(f"{scenario}-adm-pareto", url)[21:]))
    print(f"   a stored sampled trial (median interval between completions, SQLite, after the "
          f"warm start): nominal {gaps['paper'] * 1e3:.2f} ms, robust "
          f"{gaps['paper-robust'] * 1e3:.2f} ms: ratio "
          f"{gaps['paper-robust'] / gaps['paper']:.2f} (target <= 2)")
    for refine in (False, True):
        a, b = walls["paper", refine], walls["paper-robust", refine]
        print(f"   run --trials 200 {'--refine   ' if refine else '--no-refine'} (no bound "
              f"process, --no-report): nominal {a:5.1f} s, robust {b:5.1f} s: ratio "
              f"{b / a:.2f} (target <= 3)")


def bench_samplers() -> None:
    """The global samplers with the refinement in place: the 200-trial hypervolume of the
    main job over five seeds, as a fraction of the 20,000-evaluation NSGA-II reference."""
    import tempfile
    from pathlib import Path

    from halfcar_tune.study.engine.front import hypervolume
    from halfcar_tune.study.store.opening import load_existing_study

    print("8. sampler choice (default scenario, pareto, 200 trials with refinement, seeds 0-4)")
    t0 = time.perf_counter()
    hv_ref = hypervolume(_reference_front(20_000))
    print(f"   reference hypervolume {hv_ref:.4f} ({time.perf_counter() - t0:.0f} s)")
    tmp = Path(tempfile.mkdtemp(prefix="halfcar-samplers-"))
    print(f"   {'sampler':8s}" + "".join(f"{f'seed {k}':>9s}" for k in range(5))
          + f"{'mean':>9s}{'worst':>9s}")
    for sampler in ("nsga2", "tpe", "qmc", "random"):
        ratios = []
        for seed in range(5):
            url = f"sqlite:///{tmp / f'{sampler}-{seed}'}.db"
            _run_cli(["run", "--trials", "200", "--sampler", sampler, "--seed", str(seed),
                      "--storage", url, "--quiet", "--no-report", "--out",
                      str(tmp / f"{sampler}-{seed}")])
            study = load_existing_study("paper-adm-pareto", url)
            feas = [t.values for t in study.trials if t.state.name == "COMPLETE"
                    and all(v <= 0 for v in t.constraints.values())]
            ratios.append(hypervolume(feas) / hv_ref)
        print(f"   {sampler:8s}" + "".join(f"{r:9.3f}" for r in ratios)
              + f"{np.mean(ratios):9.3f}{min(ratios):9.3f}")
    print("   (GPSampler: not measured, it needs PyTorch, which halfcar-tune does not ship)")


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
        from halfcar_tune.study.engine.front import pareto_mask

        F, ok, _, _ = self.arrays(**budget)  # type: ignore[arg-type]
        P = F[ok]
        return P[pareto_mask(P)] if len(P) else P

    def reached(self, target: float, **budget: float) -> tuple[float, float] | None:
        """``(cpu, wall)`` [s] when the hypervolume of the feasible points evaluated so far
        first reached ``target`` within the budget, or None (bisection on the rows: the
        hypervolume of a growing set only grows)."""
        from halfcar_tune.study.engine.front import hypervolume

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
    from halfcar_tune.study.engine.config import SearchConfig
    from halfcar_tune.study.engine.front import FrontQuality, is_feasible
    from halfcar_tune.study.engine.worker import StopFlag, Worker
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
    from halfcar_tune.study.engine.front import hypervolume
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


def bench_verify() -> None:
    """Issue 20's figures: the nonlinear simulator's speed, the cost of verifying the front in
    ``run``, and the best comfort the verified front offers against the LMI bound."""
    import tempfile

    import optuna

    from halfcar_tune.compute.evaluate import make_design, prepare
    from halfcar_tune.compute.nonlinear import simulate_nonlinear
    from halfcar_tune.model.road import generate_profile
    from halfcar_tune.study.tables.results import pareto_frame, trials_frame
    from halfcar_tune.study.yardsticks.yardstick import cached_bound

    print("10. designs that survive the car (default scenario, seed 0)")
    plant = prepare("paper")
    duration = 300.0
    road = generate_profile(plant.scenario.road, wheelbase=plant.car.params.wheelbase,
                            duration=duration, dt=5e-4, rng=np.random.default_rng(0))
    K = make_design(plant, "adm").K
    simulate_nonlinear(plant, K, road)  # compile, or load numba's cache
    c0 = time.process_time()
    simulate_nonlinear(plant, K, road, record_every=4, settle=10.0)
    cpu = time.process_time() - c0
    print(f"   nonlinear simulation, Table 5 ADM, every nonlinearity on, 0.5 ms steps: "
          f"{duration / cpu:,.0f} x real time on one core (target >= 500 x)")
    with tempfile.TemporaryDirectory() as tmp:
        walls = {}
        for flag in ("--no-verify", "--verify"):
            url = f"sqlite:///{tmp}/{flag[2:]}.db"
            walls[flag] = _run_cli(["run", "--trials", "200", "--no-report", "--quiet",
                                    "--storage", url, "--out", f"{tmp}/{flag[2:]}", flag])
        print(f"   run --trials 200 --no-report: {walls['--no-verify']:.1f} s without the "
              f"front's verification, {walls['--verify']:.1f} s with it: ratio "
              f"{walls['--verify'] / walls['--no-verify']:.2f} (target <= 2)")
        study = optuna.load_study(study_name="paper-adm-pareto",
                                  storage=f"sqlite:///{tmp}/verify.db")
        rows = trials_frame(study)
        front = pareto_frame(rows)
        failed = int((rows["verified"] == "fail").sum())
        print(f"   verified: {int((rows['verified'] != '').sum())} designs, {failed} failed; "
              f"pareto.csv holds {len(front)}, every one verified 'pass': "
              f"{bool((front['verified'] == 'pass').all())}")
        bound = cached_bound(plant)
        best = float(front["comfort"].min()) if not front.empty else float("nan")
        if bound is not None and bound.feasible:
            print(f"   best comfort that passes {best:.5g} = {best / bound.comfort:.3f} x the "
                  f"LMI bound {bound.comfort:.5g} (Table 3 limits only; the bound relaxes the "
                  "buildability limits)")
        else:
            print(f"   best comfort that passes {best:.5g} (no LMI bound cached: run "
                  "`halfcar-tune bound`)")


def bench_lqg() -> None:
    print("11. one sampled LQG trial against one state-feedback trial (target <= 4 x): "
          "measure() on the same 20 random weight sets of the search box, as a trial runs "
          "it (design, the cached Kalman filter, the covariance, the gain constraints; "
          "paper-sensors raw comfort against paper), interleaved; then the parts")
    import itertools

    from halfcar_tune.compute.evaluate import evaluate_design, make_design, prepare
    from halfcar_tune.compute.lqg import evaluate_lqg, lqg_design
    from halfcar_tune.compute.sampled import sample_plant
    from halfcar_tune.errors import HalfcarError
    from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
    from halfcar_tune.study.engine.objectives import measure

    plant = prepare("paper")
    ps = prepare("paper-sensors")
    assert ps.scenario.sensors is not None
    rng = np.random.default_rng(0)
    sets = [Weights(**{n: float(10 ** rng.uniform(-3, 3)) for n in TABLE3_VARIABLES})
            for _ in range(20)]
    stable = []
    for w in sets:  # the weight sets whose sampled loop is stable (a failed trial is cheap)
        try:
            measure(ps, "adm", w, controller="lqg")
            stable.append(w)
        except HalfcarError:
            pass
    st_it, lqg_it = itertools.cycle(stable), itertools.cycle(stable)
    sp = sample_plant(ps, ps.scenario.sensors)
    sp_nowk = sample_plant(ps, ps.scenario.sensors, wk=False)
    ctrl = lqg_design(sp, make_design(ps, "adm"))
    med = interleaved_medians({
        "state_trial": lambda: measure(plant, "adm", next(st_it)),
        "lqg_trial": lambda: measure(ps, "adm", next(lqg_it), controller="lqg"),
        "state": lambda: evaluate_design(plant, make_design(plant, "adm")),
        "lqg": lambda: evaluate_lqg(sp, lqg_design(sp, make_design(ps, "adm"))),
        "lqg_nowk": lambda: evaluate_lqg(sp_nowk, lqg_design(sp_nowk, make_design(ps, "adm"))),
        "full": lambda: evaluate_lqg(sp, ctrl, method="full"),
        "structured": lambda: evaluate_lqg(sp, ctrl),
    }, rounds=20, block={"full": 5, "structured": 5})
    ratio = med["lqg_trial"] / med["state_trial"]
    print(f"   per trial ({len(stable)} of 20 weight sets stable when sampled): state feedback "
          f"{med['state_trial'] * 1e3:.3f} ms, LQG {med['lqg_trial'] * 1e3:.3f} ms = "
          f"{ratio:.2f} x (target 4: {'met' if ratio <= 4 else 'missed'})")
    st = med["state"]
    print(f"   Table 5 ADM again and again (its continuous design cached): state feedback "
          f"{st * 1e3:.3f} ms; LQG {med['lqg'] * 1e3:.3f} ms = {med['lqg'] / st:.2f} x "
          f"with the Wk filters, {med['lqg_nowk'] / st:.2f} x without (the raw comfort)")
    print(f"   the covariance alone: by blocks {med['structured'] * 1e3:.3f} ms, the full "
          f"discrete Lyapunov equation {med['full'] * 1e3:.3f} ms "
          f"({med['full'] / med['structured']:.2f} x)")
    print("12. the output-feedback bound and a 200-trial LQG run beside it, on paper-sensors "
          "and on paper-sensors without its buildability limits (target: best LQG comfort <= "
          "1.15 x the bound; run <= 3 x the main job)")
    import dataclasses
    import tempfile

    from halfcar_tune.model.buildable import Buildable
    from halfcar_tune.model.scenario import load_scenario
    from halfcar_tune.study.engine.search import tune
    from halfcar_tune.study.yardsticks.sensor_bounds import sensor_bounds

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        tune(trials=200, scenario="paper", storage=f"sqlite:///{tmp}/main.db")
        t_main = time.perf_counter() - t0
        print(f"   the main job's search: {t_main:.1f} s (paper, 200 trials, front verified)")
        base = load_scenario("paper-sensors")
        plain = dataclasses.replace(base, name="paper-sensors-plain", buildable=Buildable())
        for label, sc in (("paper-sensors", base), ("without buildability limits", plain)):
            t0 = time.perf_counter()
            sb = sensor_bounds(prepare(sc))
            t_bound = time.perf_counter() - t0
            assert sb is not None
            t0 = time.perf_counter()
            r = tune(trials=200, scenario=sc, storage=f"sqlite:///{tmp}/{sc.name}.db")
            t_run = time.perf_counter() - t0
            feas = [t.values[0] for t in r.study.get_trials()
                    if t.values is not None and all(c <= 0 for c in t.constraints.values())]
            best = min(feas) if feas else float("nan")
            print(f"   {label}: sampled state feedback {sb.state.comfort:.5g}, output-feedback "
                  f"bound {sb.sensors.comfort:.5g} ({sb.sensors.status}; both in "
                  f"{t_bound:.2f} s); 200 LQG trials in {t_run:.1f} s = "
                  f"{t_run / t_main:.2f} x the main job; best feasible comfort {best:.5g} = "
                  f"{best / sb.sensors.comfort:.3f} x the bound")


def bench_robustness() -> None:
    """The robustness measures' cost (issue 28): one trial's design and measures with the
    scenario's [robustness] limits against the same without them, state feedback on paper
    and the LQG controller on paper-sensors, measured interleaved; and the refinement step's
    Jacobian (measure_sensitivity) on paper, whose robustness rows are screened."""
    import dataclasses

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.model.robustness import Robustness
    from halfcar_tune.study.engine.objectives import measure, measure_sensitivity

    print("12. robustness measures (issue 28): the cost per design evaluation")
    for name, controller in (("paper", "state"), ("paper-sensors", "lqg")):
        on = prepare(name)
        off = prepare(dataclasses.replace(on.scenario, robustness=Robustness(),
                                          calibration=None))
        w = on.scenario.weights
        t_off, t_on = paired_medians(
            lambda p=off, w=w, c=controller: measure(p, "adm", w, controller=c),
            lambda p=on, w=w, c=controller: measure(p, "adm", w, controller=c), calls=60)
        print(f"   {name} ({controller}): one trial {t_off * 1e3:.2f} ms without the limits, "
              f"{t_on * 1e3:.2f} ms with them: ratio {t_on / t_off:.2f}")
    on = prepare("paper")
    off = prepare(dataclasses.replace(on.scenario, robustness=Robustness(), calibration=None))
    w = on.scenario.weights
    t_off, t_on = paired_medians(lambda: measure_sensitivity(off, "adm", w),
                                 lambda: measure_sensitivity(on, "adm", w), calls=60)
    print(f"   paper: one refinement Jacobian {t_off * 1e3:.2f} ms without, {t_on * 1e3:.2f} ms "
          f"with the limits (rows screened a quarter inside them): ratio {t_on / t_off:.2f}")


def _cma_gain(plant: object, K0: np.ndarray, R: np.ndarray, cpu: float, seed: int
              ) -> tuple[float, int]:
    """CMA-ES (pycma) on the 24 entries of the gain, coordinates ``K = K0 + x |K0|`` as the
    search's gain solve uses them, from step 0.02, minimising comfort + 10 (sum of squared
    constraint violations) + 2 when infeasible (the search's penalty score; an unstable gain
    scores 10 plus its spectral abscissa), restarted with a doubled population whenever it
    stops, for ``cpu`` seconds of process time: the best feasible comfort it met and its
    evaluations."""
    import cma

    from halfcar_tune.study.engine.gain_refine import gain_scale, plant_solver

    measure_design, _, design_gain = plant_solver(plant, "raw")  # type: ignore[arg-type]
    scale = gain_scale(K0)
    best = [float("inf")]
    count = [0]

    from halfcar_tune.errors import HalfcarError

    car = plant.car  # type: ignore[attr-defined]

    def f(x: np.ndarray) -> float:
        count[0] += 1
        K = K0 + np.asarray(x).reshape(K0.shape) * scale
        try:
            m = measure_design(design_gain(K, R))
        except HalfcarError:  # an unstable gain: no design
            m = None
        if m is None:  # graded by how unstable, so that the fitness is not flat
            return 10.0 + float(max(0.0, np.linalg.eigvals(car.A - car.B @ K).real.max()))
        if m.feasible:
            best[0] = min(best[0], m.comfort)
        return m.score

    t0 = time.process_time()
    restart = 0
    while time.process_time() - t0 < cpu:  # restarts, doubling the population, until the CPU
        es = cma.CMAEvolutionStrategy(np.zeros(K0.size), 0.02, {
            "seed": seed + 1 + restart, "verbose": -9, "bounds": [-5, 5],
            "popsize": (4 + int(3 * np.log(K0.size))) * 2 ** restart})
        while time.process_time() - t0 < cpu and not es.stop():
            xs = es.ask()
            es.tell(xs, [f(x) for x in xs])
        restart += 1
    return best[0], count[0]


def bench_gain() -> None:
    import os
    import tempfile
    from pathlib import Path

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.compute.weighting import GainSpec
    from halfcar_tune.model.robustness import RECOMMENDED
    from halfcar_tune.study.engine import objectives
    from halfcar_tune.study.engine.front import hypervolume
    from halfcar_tune.study.engine.gain_refine import plant_solver, solve_gain
    from halfcar_tune.study.store.opening import load_existing_study
    from halfcar_tune.study.tables.results import (
        best_feasible_designs,
        best_feasible_weights,
        trials_frame,
    )
    from halfcar_tune.study.yardsticks.yardstick import checked_direct

    print("13. the gain refinement (paper, 200 trials, seeds 0 to 2)")
    plant = prepare("paper")
    t0 = time.perf_counter()
    ref = _reference_front(20_000)
    hv_ref = hypervolume(ref)
    print(f"   reference: 20,000 in-memory NSGA-II evaluations of the weights, hypervolume "
          f"{hv_ref:.4f}, best comfort {ref[:, 0].min():.4f} ({time.perf_counter() - t0:.0f} s)")
    tmp = Path(tempfile.mkdtemp(prefix="halfcar-gain-"))
    os.environ["HALFCAR_BOUND_CACHE"] = str(tmp / "cache.json")
    print(f"   {'seed':>4} {'wall s':>7} {'without':>8} {'ratio':>6} {'best':>7} {'weights':>8} "
          f"{'direct':>8} {'best/direct':>11} {'HV/ref':>7} {'CPU s':>6}")
    for seed in range(3):
        runs = {}
        for flag in ("--gain-refine", "--no-gain-refine"):
            url = f"sqlite:///{tmp / f'{flag}-{seed}'}.db"
            c0 = os.times()
            wall = _run_cli(["run", "--trials", "200", "--seed", str(seed), flag,
                             "--storage", url, "--quiet", "--no-report",
                             "--out", str(tmp / f"{flag}-{seed}")])
            c1 = os.times()
            cpu = (c1.children_user + c1.children_system) - (c0.children_user
                                                            + c0.children_system)
            runs[flag] = (wall, cpu, trials_frame(load_existing_study("paper-adm-pareto", url)))
        (wall, cpu, trials), (wall_w, _, trials_w) = runs["--gain-refine"], runs[
            "--no-gain-refine"]
        feas = trials[trials["feasible"]]
        best = float(feas["comfort"].min())
        best_w = float(trials_w[trials_w["feasible"]]["comfort"].min())
        direct = checked_direct(plant, best_feasible_designs(trials, 3), solve="always",
                                path=tmp / f"direct-{seed}.json").result
        hv = hypervolume(feas[["comfort", "handling", "force"]].to_numpy()) / hv_ref
        d = direct.comfort if direct is not None else float("nan")
        print(f"   {seed:4d} {wall:7.1f} {wall_w:8.1f} {wall / wall_w:6.2f} {best:7.4f} "
              f"{best_w:8.4f} {d:8.4f} {best / d:11.3f} {hv:7.4f} {cpu:6.1f}")
        if seed == 0:
            start = best_feasible_weights(trials, 1)[0]
            d0 = objectives.design(plant, "adm", start)
            assert d0.problem is not None
            cma_best, n = _cma_gain(plant, d0.K, d0.problem.R, cpu, seed)
            print(f"   peer: CMA-ES (pycma) on the gain from the same start, {cpu:.0f} s CPU "
                  f"(the run's), {n} evaluations: best feasible comfort {cma_best:.4f} "
                  f"({cma_best / best:.3f} x the run's)")
            # the whole recommended robustness set (paper relaxes its load and offset limits)
            from dataclasses import replace
            held = replace(plant.scenario, robustness=RECOMMENDED)
            loaded = prepare(held)
            r = solve_gain(d0.K, d0.problem.R, *plant_solver(loaded, "raw"))
            if r.K is not None:
                m = objectives.measure(loaded, "adm", GainSpec(r.K, d0.problem.R))
                print(f"   under the whole recommended [robustness] set, the gain solve from "
                      f"the best weight design: comfort {r.value:.4f}, feasible "
                      f"{m.feasible}, passenger force {m.robust['load_force']:.0f} N, "
                      f"worst offset force {m.robust['offset_force']:.0f} N")
            else:
                print("   under the whole recommended [robustness] set: no feasible gain "
                      "found from the best weight design")
    print("   targets (issue 29): best / direct <= 1.05; best <= 0.166 (disk margin 0.67); "
          "HV / ref >= 0.99; wall ratio <= 1.5")


def bench_export() -> None:
    print("14. the export (issue 30): every feasible front design of a 200-trial paper-sensors "
          "run (seed 0), and every non-dominated complete trial, exported as `controller` "
          "does: the exported (balanced) realisation's float32 and float64 errors on the "
          "verification roads against the design's own realisation in float64 (target "
          "float32 <= 0.1 N), the design realisation's float32 error beside it, and the time "
          "of one export over one trial's evaluation")
    import tempfile

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.compute.lqg import evaluate_lqg
    from halfcar_tune.errors import HalfcarError
    from halfcar_tune.output.export import FLOAT32_TARGET, build_export
    from halfcar_tune.study.engine.front import pareto_mask
    from halfcar_tune.study.engine.objectives import OBJECTIVES, lqg_controller, sampled_plant
    from halfcar_tune.study.engine.search import tune
    from halfcar_tune.study.tables.results import pareto_frame, row_weights, trials_frame

    plant = prepare("paper-sensors")
    sp = sampled_plant(plant)
    with tempfile.TemporaryDirectory() as tmp:
        r = tune(trials=200, scenario="paper-sensors", storage=f"sqlite:///{tmp}/s.db")
        frame = trials_frame(r.study)
    front = pareto_frame(frame)
    done = frame[frame["state"] == "COMPLETE"].dropna(subset=list(OBJECTIVES))
    nd = done[pareto_mask(done[list(OBJECTIVES)].to_numpy())]
    for label, rows in (("feasible front", front), ("non-dominated, any feasibility", nd)):
        worst32, worst64, design32, t_ex, t_ev, n, failed = 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0
        loop32, unstable, stable_loop32 = 0.0, 0, 0.0
        for _, row in rows.iterrows():
            w = row_weights(row)
            t0 = time.perf_counter()
            try:
                ctrl = lqg_controller(plant, "adm", w, sp)
                ev = evaluate_lqg(sp, ctrl)
            except HalfcarError:
                failed += 1
                continue
            t1 = time.perf_counter()
            ex = build_export(plant, sp, ctrl, kind="lqg", design={}, source=None,
                              x90=ev.x90, spectral_radius=ev.spectral_radius,
                              rng=np.random.default_rng(0))
            t2 = time.perf_counter()
            t_ev += t1 - t0
            t_ex += t2 - t1
            n += 1
            pr = ex.precision
            worst32 = max(worst32, max(pr.float32))
            worst64 = max(worst64, max(pr.float64))
            design32 = max(design32, max(pr.design_float32))
            loop32 = max(loop32, max(pr.loop_float32))
            if pr.controller_stable:
                stable_loop32 = max(stable_loop32, max(pr.loop_float32))
            else:
                unstable += 1
        print(f"   {label}: {n} designs exported ({failed} not designable, {unstable} whose "
              f"controller is unstable on its own): float32 error in closed loop at most "
              f"{loop32:.3g} N, {stable_loop32:.3g} N for the stable controllers (target "
              f"{FLOAT32_TARGET:g}: {'met' if stable_loop32 <= FLOAT32_TARGET else 'missed'}); "
              f"replaying the verification roads {worst32:.3g} N; float64 {worst64:.2g} N; "
              f"the design realisation in float32 up to {design32:.3g} N; one export "
              f"{t_ex / max(n, 1):.2f} s = {t_ex / max(t_ev, 1e-9):.0f} x one evaluation")


SECTIONS = {"evaluation": bench_evaluation, "search": bench_search, "report": bench_report,
            "bound": bench_bound, "quality": bench_quality, "robust": bench_robust,
            "storage": bench_storage, "samplers": bench_samplers, "peers": bench_peers,
            "lqg": bench_lqg, "verify": bench_verify, "robustness": bench_robustness,
            "gain": bench_gain, "export": bench_export}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("sections", nargs="*", help=f"any of {', '.join(SECTIONS)} (all)")
    args = parser.parse_args()
    for name in args.sections or SECTIONS:
        if name not in SECTIONS:
            parser.error(f"unknown section {name!r}")
        SECTIONS[name]()


if __name__ == "__main__":
    main()
