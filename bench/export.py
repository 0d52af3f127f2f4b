"""Section 14: the export's float32 error."""

from __future__ import annotations

import time

import numpy as np


def bench_export() -> None:
    print("14. the export (issue 30): every feasible front design of a 200-trial paper-sensors "
          "run (seed 0), and every non-dominated complete trial, exported as `controller` "
          "does: the exported (balanced) realisation's float32 and float64 errors on the "
          "verification roads against the design's own realisation in float64 (target "
          "float32 <= 0.1 N), the design realisation's float32 error beside it, and the time "
          "of one export over one trial's evaluation")
    import tempfile

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.compute.lqg_statistics import evaluate_lqg
    from halfcar_tune.errors import HalfcarError
    from halfcar_tune.output.export import FLOAT32_TARGET, build_export
    from halfcar_tune.study.engine.search import tune
    from halfcar_tune.study.problem.front import pareto_mask
    from halfcar_tune.study.problem.objectives import OBJECTIVES, lqg_controller, sampled_plant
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
