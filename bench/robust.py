"""Sections 6 and 12 (robustness): robust tuning over operating conditions, and
the robustness measures' cost."""

from __future__ import annotations

import numpy as np

from .common import _run_cli, paired_medians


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
    from halfcar_tune.study.problem.objectives import measure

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


def bench_robustness() -> None:
    """The robustness measures' cost (issue 28): one trial's design and measures with the
    scenario's [robustness] limits against the same without them, state feedback on paper
    and the LQG controller on paper-sensors, measured interleaved; and the refinement step's
    Jacobian (measure_sensitivity) on paper, whose robustness rows are screened."""
    import dataclasses

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.model.robustness import Robustness
    from halfcar_tune.study.problem.objectives import measure, measure_sensitivity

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
