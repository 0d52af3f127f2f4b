"""Benchmarks of halfcar-tune (run by ``make bench``; not a test).

Every speed is reported beside a reference measured in the same run, as a ratio, because the
machines are noisy. Sections:

1. One design evaluation (Riccati + covariance of every response): median time, its ratio to
   python-control (``control.lqr`` + ``control.lyap``) on the same problem, and to a
   time-domain simulation long enough to estimate every x90 within 3 % (two standard errors).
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


def bench_evaluation() -> None:
    import control

    from halfcar_tune.compute.evaluate import evaluate_design, make_design, prepare
    from halfcar_tune.compute.simulate import simulate

    plant = prepare("paper")
    ours = median_time(lambda: evaluate_design(plant, make_design(plant, "adm")))
    prob = make_design(plant, "adm").problem
    assert prob is not None
    aug = plant.aug
    EE = aug.W * np.outer(aug.E, aug.E)

    def with_control() -> object:
        K, _, _ = control.lqr(prob.A, prob.B, prob.Q, prob.R, prob.N)
        Acl, C = aug.closed_loop(np.asarray(K))
        X = control.lyap(Acl, EE)
        return np.einsum("ij,jk,ik->i", C, X, C)

    ref = median_time(with_control, repeat=9, number=30)
    d = make_design(plant, "adm")
    t0 = time.perf_counter()
    sim = simulate(plant, d, duration=1000.0, rng=np.random.default_rng(0))
    t_sim = time.perf_counter() - t0
    worst = max(sim.x90_standard_error().values())
    # two standard errors within 3 %: SE <= 1.5 %, and SE scales as 1/sqrt(duration)
    needed = 1000.0 * (worst / 0.015) ** 2
    t_needed = t_sim * (needed + sim.settle) / (1000.0 + sim.settle)
    print("1. one design evaluation (ADM, Table 5 weights, all 16 responses)")
    print(f"   median                      {ours * 1e3:8.3f} ms   (target <= 0.5 ms)")
    print(f"   python-control lqr+lyap     {ref * 1e3:8.3f} ms   ratio {ref / ours:5.2f}x "
          "(target >= 2x)")
    print(f"   simulation for x90 +-3 %    {t_needed:8.3f} s    ({needed:.0f} s of road; "
          f"worst SE {worst * 100:.2f} % in 1000 s) ratio {t_needed / ours:,.0f}x")


SECTIONS = {"evaluation": bench_evaluation}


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
