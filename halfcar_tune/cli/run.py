"""``run``: the main job, a search of the ten weights of one method, with its summary,
yardstick, CSV files and report."""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from halfcar_tune.cli._options import (
    PROG,
    Commands,
    check_writable,
    positive_int,
    scenario_arg,
    seed_number,
)
from halfcar_tune.errors import HalfcarError

if TYPE_CHECKING:
    import optuna

    from halfcar_tune.compute.evaluate import Plant
    from halfcar_tune.study.engine.config import SearchConfig
    from halfcar_tune.study.store.storage import StorageSpec

__all__ = ["register"]


def _cmd_run(args: argparse.Namespace) -> int:
    from halfcar_tune.output.folders import report_folder
    from halfcar_tune.study.engine.config import SearchConfig, default_study_name
    from halfcar_tune.study.store.opening import open_or_create_study
    from halfcar_tune.study.store.storage import parse_storage

    # validate everything before the study is touched
    scenario = scenario_arg(args.scenario, notices=sys.stdout)
    parse_storage(args.storage)
    name = args.study_name or default_study_name(scenario.name, args.method, args.mode,
                                                 args.comfort)
    config = SearchConfig(scenario=scenario, method=args.method, mode=args.mode,
                          comfort=args.comfort, study_name=name, storage=args.storage,
                          seed=args.seed, jobs=args.jobs, sampler=args.sampler,
                          timeout=args.timeout, trials=args.trials, refine=args.refine)
    out = report_folder(name, args.out)
    check_writable(out)
    opened = open_or_create_study(config)  # the storage answers, the study matches, or an error
    print(f"study {name} in {args.storage}: {args.trials} complete trials, scenario "
          f"{scenario.name}, method {args.method}, mode {args.mode}, sampler {args.sampler}, "
          f"seed {args.seed}, jobs {args.jobs}", flush=True)
    return _run_and_report(args, config, opened, out)


def _run_and_report(args: argparse.Namespace, config: SearchConfig,
                    opened: tuple[optuna.Study, StorageSpec], out: Path) -> int:
    from tqdm import tqdm

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.output.study_tables import summary_frame, summary_text, write_study_csvs
    from halfcar_tune.study.engine.search import Progress, search

    scenario = config.scenario

    bar = tqdm(total=args.trials, unit="trial", dynamic_ncols=True, mininterval=0.2,
               disable=True if args.quiet else None, file=sys.stdout)

    def progress(p: Progress) -> None:
        bar.n = p.complete
        bar.set_postfix_str(f"feasible {p.feasible}, best comfort {p.best_comfort:.4g}"
                            if p.feasible else "no feasible trial yet", refresh=False)
        bar.refresh()

    from halfcar_tune.study.yardsticks.yardstick import start_bound, start_robust_bound

    start = start_robust_bound if scenario.conditions is not None else start_bound
    bound_proc = start(scenario) if args.comfort == "raw" else None
    try:
        result = search(config, opened=opened, progress=progress)
    except HalfcarError:
        if bound_proc is not None:
            bound_proc.kill()
        raise
    finally:
        bar.close()
    study = result.study
    trials_csv, pareto_csv, trials = write_study_csvs(study, out)
    plant = prepare(scenario)
    print(summary_text(summary_frame(trials, plant, args.method, args.comfort)))
    if scenario.conditions is not None:
        print(f"(on {scenario.name} every objective and x90 / limit above is the worst case over "
              f"its {len(scenario.conditions)} conditions, each design made on the nominal "
              f"{scenario.conditions.names[0]}; handling divides by each condition's own "
              "static tyre deflections; trials.csv has every condition's x90)")
    if bound_proc is not None and scenario.conditions is not None:
        _wait_for_bounds(plant, bound_proc)
    elif bound_proc is not None:
        if bound_proc.poll() is None:
            sys.stderr.write(f"{PROG}: waiting for the LMI bound computation (at most "
                             "300 s)\n")
            sys.stderr.flush()
        try:
            bound_proc.wait(timeout=300)
        except subprocess.TimeoutExpired:
            bound_proc.kill()
    feas = trials[trials["feasible"]]
    best = float(feas["comfort"].min()) if not feas.empty else math.nan
    if scenario.conditions is not None:  # the nominal bound and direct gain do not apply
        if args.comfort == "raw":
            for line in _robust_yardstick_lines(plant, feas, trials, method=args.method,
                                                comfort=args.comfort):
                print(line)
    else:
        from halfcar_tune.study.yardsticks.yardstick import checked_bound, direct_after_run

        checked = (checked_bound(plant, best) if args.comfort == "raw"
                   else None)
        bound = checked.result if checked is not None else None
        for line in checked.notes if checked is not None else ():
            print(line)
        if bound is not None and not bound.feasible:
            print("LMI bound: no linear state feedback meets every limit of this scenario")
        elif not feas.empty:
            from halfcar_tune.output.ladder import ladder_lines

            bound_value = bound.comfort if bound is not None else None
            direct = direct_after_run(plant, trials, method=args.method, comfort=args.comfort,
                                      bound=bound_value or math.nan)
            for line in direct.notes:
                print(line)
            for line in ladder_lines(best, bound_value, direct.result, comfort=args.comfort):
                print(line)
    n_complete = int((trials["state"] == "COMPLETE").sum())
    n_feasible = int(trials["feasible"].sum())
    n_fail = int((trials["state"] == "FAIL").sum())
    q = result.quality
    if q is not None and q.hypervolume is not None:
        print(f"hypervolume of the feasible front {q.hypervolume:.4f} (reference point: every "
              "objective at its limit, (1, 1, 1))")
    effort = (f"; {q.refined} refined, {q.evaluations} design evaluations in all"
              if q is not None else "")
    print(f"{n_complete} complete ({n_feasible} feasible{effort}), {n_fail} failed")
    print(f"wrote {trials_csv}")
    print(f"wrote {pareto_csv}")
    if not args.no_report and not result.interrupted:
        from halfcar_tune.output.report import build_report

        files = build_report(study, out, seed=args.seed)
        print(f"wrote {files[1]}")
    if result.interrupted:
        print("interrupted: the study is saved; rerun the same command to continue")
        return 130
    return 0


def _wait_for_bounds(plant: Plant, proc: Any) -> None:
    """Wait for the per-condition bounds of a robust run, one stderr line per bound as it
    lands (:func:`~halfcar_tune.study.yardsticks.yardstick.wait_for_robust_bounds`)."""
    from halfcar_tune.study.yardsticks.yardstick import wait_for_robust_bounds

    def say(line: str) -> None:
        sys.stderr.write(f"{PROG}: {line}\n")
        sys.stderr.flush()

    wait_for_robust_bounds(plant, proc, say=say)


def _nearest_miss(plant: Plant, trials: Any) -> str:
    """Where the design nearest to feasible (the least largest x90 / limit over every
    condition and variable) fails, from the per-condition columns of the trials."""
    from halfcar_tune.model.scenario import TABLE3_VARIABLES

    conds = plant.scenario.conditions
    done = trials[trials["state"] == "COMPLETE"]
    if conds is None or done.empty:
        return ""
    lim = plant.scenario.limits.as_dict()
    cols = [(c, v) for c in conds.names for v in TABLE3_VARIABLES]
    ratios = done[[f"{c}:x90_{v}" for c, v in cols]].to_numpy(dtype=float) / [
        lim[v] for _, v in cols]
    worst = ratios.max(axis=1)
    i = int(worst.argmin())
    c, v = cols[int(ratios[i].argmax())]
    return (f"; the nearest design, trial {int(done.iloc[i]['number'])}, exceeds "
            f"{c}:{v} by {100 * (worst[i] - 1):.3g} %")


def _robust_yardstick_lines(plant: Plant, feasible: Any, trials: Any = None, *,
                            method: str = "adm", comfort: str = "raw") -> list[str]:
    """The robust run's yardstick: the best worst-case comfort against the largest cached
    per-condition LMI bound, or the conditions on which no linear feedback is feasible; the
    cached robust direct-gain optimum only once checked (its notes say how)."""
    from halfcar_tune.study.yardsticks.yardstick import cached_robust_bound

    rb = cached_robust_bound(plant)
    n = len(rb.bounds)
    if rb.infeasible:
        return [f"LMI bound: on condition {b.condition} no linear state feedback meets every "
                f"limit (relaxing one of {', '.join(b.relax) or 'no single limit'} alone would "
                "change that), so no design is feasible on every condition"
                for b in rb.infeasible]
    top = rb.largest
    if top is None:
        return [f"robust yardstick: no per-condition LMI bound computed yet (run halfcar-tune "
                f"bound --scenario {plant.scenario.name})"]
    if rb.computed < n:  # a partial set: its largest is no yardstick, so no ratio or ladder
        return [f"yardstick incomplete: {rb.computed} of {n} bounds computed; run "
                f"`halfcar-tune bound --scenario {plant.scenario.name}` to finish"]
    if feasible.empty:
        miss = _nearest_miss(plant, trials) if trials is not None else ""
        return [f"robust yardstick: largest per-condition LMI bound {top.comfort:.5g} "
                f"({top.condition}; {rb.computed} of {n} conditions computed): every condition "
                "alone admits a feasible linear feedback, but no design found is feasible on "
                f"every condition{miss}"]
    best = float(feasible["comfort"].min())
    lines = [f"best worst-case comfort {best:.5g} is {best / top.comfort:.3f} x the largest "
             f"per-condition LMI bound {top.comfort:.5g} ({top.condition}; {rb.computed} of "
             f"{n} conditions computed; a lower bound on the worst case of any linear feedback)"]
    from halfcar_tune.study.yardsticks.yardstick import robust_direct_after_run

    checked = robust_direct_after_run(plant, trials if trials is not None else feasible,
                                      method=method, comfort=comfort, bound=top.comfort)
    lines += checked.notes
    direct = checked.result
    if direct is not None and direct.status == "feasible":
        lines.append(f"the ladder: largest per-condition LMI bound {top.comfort:.5g} (1) <= "
                     f"direct-gain optimum on every condition {direct.comfort:.5g} "
                     f"({direct.comfort / top.comfort:.3f} x) <= best weight design {best:.5g} "
                     f"({best / top.comfort:.3f} x)")
    else:
        lines.append(f"(for the middle rung: halfcar-tune direct --from-study <this study>, "
                     f"about 20 s a start on {n} conditions)")
    return lines


def register(c: Commands) -> None:
    """Add ``run``."""
    p = c.add("run", f"search the ten weights ({c.weight_names}) of one method (the main job)")
    p.add_argument("--trials", type=positive_int, default=200, metavar="N",
                   help="complete trials the study ends with; a rerun tops it up (default 200)")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH", help=c.scenario_help)
    p.add_argument("--method", default="adm", choices=["cm", "adm"],
                   help="cm (states and forces weighted) or adm (passenger accelerations "
                   "weighted too) (default adm)")
    p.add_argument("--mode", default="pareto", choices=["pareto", "penalty"],
                   help="pareto: three objectives, comfort, handling and force, subject to the "
                   "limits; penalty: comfort plus a penalty on every exceeded limit "
                   "(default pareto)")
    p.add_argument("--comfort", default="raw", choices=["raw", "wk"],
                   help="passenger acceleration measure: raw or ISO 2631-1 Wk-weighted "
                   "(default raw)")
    p.add_argument("--study-name", metavar="NAME",
                   help="study name (default <scenario>-<method>-<mode>, -wk appended with "
                   "--comfort wk)")
    p.add_argument("--storage", default=c.default_storage, metavar="URL", help=c.storage_help)
    p.add_argument("--seed", type=seed_number, default=0, metavar="N",
                   help="seed of the samplers, a whole number >= 0 (default 0)")
    p.add_argument("--jobs", type=positive_int, default=1, metavar="N",
                   help="worker processes (default 1)")
    p.add_argument("--sampler", default="auto", choices=["auto", "tpe", "nsga2", "qmc", "random"],
                   help="auto: NSGA-II in pareto mode, TPE in penalty mode; qmc: scrambled "
                        "Sobol points (default auto)")
    p.add_argument("--timeout", type=float, metavar="S",
                   help="stop starting trials after S seconds")
    p.add_argument("--refine", action=argparse.BooleanOptionalAction, default=True,
                   help="spend the last half of the trials (at most 100) on local SLSQP "
                        "refinement of the front (default: on)")
    p.add_argument("--out", metavar="DIR", help=c.out_help)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-report", action="store_true",
                   help="write the CSV files but not the report")
    p.set_defaults(func=_cmd_run)
