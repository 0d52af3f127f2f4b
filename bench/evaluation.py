"""Section 1: one design evaluation, the search's inner loop."""

from __future__ import annotations

import time

import numpy as np

from .common import interleaved_medians, paired_medians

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
    from halfcar_tune.study.problem.objectives import measure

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
