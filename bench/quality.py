"""Sections 4, 5 and 8: the search's quality against its yardsticks (the LMI
bound, the reference front), and the choice of sampler."""

from __future__ import annotations

import time

import numpy as np

from .common import _reference_front, _run_cli


def bench_bound() -> None:
    print("4. the LMI yardstick (default scenario)")
    t0 = time.perf_counter()
    from halfcar_tune.compute.evaluate import make_design, prepare
    from halfcar_tune.compute.h2_crosscheck import h2_crosscheck
    from halfcar_tune.compute.lmi import comfort_bound

    plant = prepare("paper")
    for m in ("cm", "adm"):
        r = h2_crosscheck(plant, make_design(plant, m))
        print(f"   H2 SDP vs Riccati, Table 5 {m.upper()}: {r.status}, gain rel diff "
              f"{r.gain_rel_diff:.2e} (target 1e-3), cost rel diff {r.cost_rel_diff:.2e} "
              "(target 1e-5)")
    b = comfort_bound(plant)
    print(f"   comfort bound {b.comfort:.5g} ({b.status}); its own gain recomputed reaches "
          f"{b.achieved_comfort:.5g}; {time.perf_counter() - t0:.1f} s including imports")


def _greedy_subset_hypervolume(points: np.ndarray, sizes: tuple[int, ...]) -> dict[int, float]:
    """Hypervolume of the best ``k``-point subsets of ``points``' front, chosen greedily
    (each point the one that adds most; lazily, since what a point adds only shrinks as the
    subset grows), for each ``k`` in ``sizes``: what ``k`` points on that front can reach."""
    import heapq

    from halfcar_tune.study.problem.front import hypervolume, pareto_mask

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
    from halfcar_tune.study.problem.front import hypervolume, pareto_mask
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


def bench_samplers() -> None:
    """The global samplers with the refinement in place: the 200-trial hypervolume of the
    main job over five seeds, as a fraction of the 20,000-evaluation NSGA-II reference."""
    import tempfile
    from pathlib import Path

    from halfcar_tune.study.problem.front import hypervolume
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
