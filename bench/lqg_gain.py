"""Section 16: the LQG gain task (issues 28 and 29 item 4) on ``paper-sensors``.

A 200-trial run with and without the gain task (wall time as a ratio in the same bench run,
best comfort that passes each); the direct rung of the LQG ladder, the regulator-gain solve
over the whole design state in the full :data:`~halfcar_tune.study.problem.gain_solve.STAGES`
from Table 5's and the run's three best weight designs (every limit of the search, the
filter and ``[lqg]`` structure kept); the run's best against it, against the output-feedback
bound and against the fixed-structure reference (section 15's stored gains, re-measured)."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import _run_cli


def bench_lqg_gain(seeds: tuple[int, ...] = (0,)) -> None:
    import json

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.compute.fixed_structure import FixedStructureGains, fixed_structure_controller
    from halfcar_tune.errors import HalfcarError
    from halfcar_tune.study.engine.gain_refine import lqg_start
    from halfcar_tune.study.problem import objectives
    from halfcar_tune.study.problem.gain_solve import STAGES, lqg_plant_solver, solve_gain
    from halfcar_tune.study.store.opening import load_existing_study
    from halfcar_tune.study.tables.results import best_feasible_weights, trials_frame
    from halfcar_tune.study.yardsticks.sensor_bounds import sensor_bounds

    from .fixed_structure import GAINS_FILE

    print("16. the LQG gain task (paper-sensors, 200 trials)")
    plant = prepare("paper-sensors")
    sp = objectives.sampled_plant(plant)
    ref_gains = FixedStructureGains.from_dict(json.loads(GAINS_FILE.read_text())["gains"])
    ref = objectives.measure_lqg_controller(plant, sp, fixed_structure_controller(sp, ref_gains))
    of = sensor_bounds(plant)
    of_bound = of.sensors.comfort if of is not None else float("nan")
    print(f"   fixed-structure reference (section 15's gains): comfort {ref.comfort:.4f}, "
          f"feasible {ref.feasible}; output-feedback bound {of_bound:.4f}")
    tmp = Path(tempfile.mkdtemp(prefix="halfcar-lqg-gain-"))
    os.environ["HALFCAR_BOUND_CACHE"] = str(tmp / "cache.json")
    print(f"   {'seed':>4} {'wall s':>7} {'without':>8} {'ratio':>6} {'best':>7} {'weights':>8} "
          f"{'direct':>8} {'best/direct':>11} {'best/OF':>8} {'best/ref':>8}")
    for seed in seeds:
        runs = {}
        for flag in ("--gain-refine", "--no-gain-refine"):
            url = f"sqlite:///{tmp / f'{flag}-{seed}'}.db"
            wall = _run_cli(["run", "--scenario", "paper-sensors", "--trials", "200",
                             "--seed", str(seed), flag, "--storage", url, "--quiet",
                             "--no-report", "--out", str(tmp / f"{flag}-{seed}")])
            runs[flag] = (wall, trials_frame(load_existing_study(
                "paper-sensors-adm-pareto-lqg", url)))
        (wall, trials), (wall_w, trials_w) = runs["--gain-refine"], runs["--no-gain-refine"]
        best = float(trials[trials["feasible"]]["comfort"].min())
        best_w = float(trials_w[trials_w["feasible"]]["comfort"].min())
        starts = [plant.scenario.weights, *best_feasible_weights(trials, 3)]
        direct = np.inf
        t0 = time.perf_counter()
        for w in starts:
            try:
                K0 = lqg_start(sp, objectives.lqg_controller(plant, "adm", w, sp).K)
            except HalfcarError:
                continue
            r = solve_gain(K0, np.eye(2), *lqg_plant_solver(plant, "raw"), stages=STAGES)
            if r.K is not None:
                direct = min(direct, r.value)
        direct_wall = time.perf_counter() - t0
        print(f"   {seed:4d} {wall:7.1f} {wall_w:8.1f} {wall / wall_w:6.2f} {best:7.4f} "
              f"{best_w:8.4f} {direct:8.4f} {best / direct:11.3f} {best / of_bound:8.3f} "
              f"{best / ref.comfort:8.3f}")
        print(f"   (the direct rung: {len(starts)} starts, Table 5's and the run's three best "
              f"weight designs, {direct_wall:.0f} s)")
    print("   targets: best / direct <= 1.10 (issue 29 item 4); best < the reference "
          "(issue 28); wall ratio: none set for the task (issue 28: the run within 1.5 x the "
          "plain LQG run's 37 s, not met before the task)")
