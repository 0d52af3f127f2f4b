"""Sections 11 and 12 (the output-feedback bound): the sampled LQG evaluation, and
the LQG search beside the output-feedback bound."""

from __future__ import annotations

import time

import numpy as np

from .common import interleaved_medians


def bench_lqg() -> None:
    print("11. one sampled LQG trial against one state-feedback trial (target <= 4 x): "
          "measure() on the same 20 random weight sets of the search box, as a trial runs "
          "it (design, the cached Kalman filter, the covariance, the gain constraints; "
          "paper-sensors raw comfort against paper), interleaved; then the parts")
    import itertools

    from halfcar_tune.compute.evaluate import evaluate_design, make_design, prepare
    from halfcar_tune.compute.lqg import lqg_design
    from halfcar_tune.compute.lqg_statistics import evaluate_lqg
    from halfcar_tune.compute.sampled import sample_plant
    from halfcar_tune.errors import HalfcarError
    from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
    from halfcar_tune.study.problem.objectives import measure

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
