"""Section 10: designs that survive the car (the nonlinear verification)."""

from __future__ import annotations

import time

import numpy as np

from .common import _run_cli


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
