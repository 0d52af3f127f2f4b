"""Sections 2 and 3: the weight search's and the study report's wall times."""

from __future__ import annotations

import time

import numpy as np

from .common import _run_cli


def bench_search() -> None:
    import tempfile
    from pathlib import Path

    from halfcar_tune.study.problem.objectives import OBJECTIVES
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
    from halfcar_tune.study.problem.objectives import measure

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
