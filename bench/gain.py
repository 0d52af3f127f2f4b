"""Section 13: the gain refinement, and CMA-ES on the gain as its peer."""

from __future__ import annotations

import time

import numpy as np

from .common import _reference_front, _run_cli


def _cma_gain(plant: object, K0: np.ndarray, R: np.ndarray, cpu: float, seed: int
              ) -> tuple[float, int]:
    """CMA-ES (pycma) on the 24 entries of the gain, coordinates ``K = K0 + x |K0|`` as the
    search's gain solve uses them, from step 0.02, minimising comfort + 10 (sum of squared
    constraint violations) + 2 when infeasible (the search's penalty score; an unstable gain
    scores 10 plus its spectral abscissa), restarted with a doubled population whenever it
    stops, for ``cpu`` seconds of process time: the best feasible comfort it met and its
    evaluations."""
    import cma

    from halfcar_tune.study.problem.gain_solve import gain_scale, plant_solver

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
    from halfcar_tune.study.engine.gain_refine import run_screened_gain_task, screen_weights
    from halfcar_tune.study.problem import objectives
    from halfcar_tune.study.problem.front import hypervolume
    from halfcar_tune.study.problem.gain_solve import plant_solver, solve_gain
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
            c0 = time.process_time()
            k, spec, _ = run_screened_gain_task(loaded, "adm", "raw",
                                                screen_weights(np.random.default_rng(seed)))
            if spec is not None:
                m = objectives.measure(loaded, "adm", spec)
                print(f"   the same set, the screened task (random start {k + 1}): comfort "
                      f"{m.comfort:.4f}, feasible {m.feasible}, passenger force "
                      f"{m.robust['load_force']:.0f} N, worst offset force "
                      f"{m.robust['offset_force']:.0f} N ({time.process_time() - c0:.0f} s CPU)")
            else:
                print("   the same set, the screened task: no feasible gain")
    print("   targets (issue 29): best / direct <= 1.05; best <= 0.166 (disk margin 0.67), "
          "<= 0.183 (the whole set); HV / ref >= 0.99; wall ratio <= 1.5")
