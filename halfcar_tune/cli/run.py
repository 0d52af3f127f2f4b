"""``run``: the main job, a search of the ten weights of one method, with its summary,
yardstick, CSV files and report.

The recipe is :mod:`halfcar_tune.study.engine.runner` (the search beside the bound process,
the wait, the yardstick, the exit status); here the options are parsed, the progress bar
drawn, the output layer's files written and the lines printed."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from halfcar_tune.cli._options import (
    PROG,
    Commands,
    check_writable,
    positive_int,
    scenario_arg,
    seed_number,
)
from halfcar_tune.study.engine.runner import TIMEOUT_STATUS  # a light module

if TYPE_CHECKING:
    import optuna

    from halfcar_tune.study.problem.config import SearchConfig
    from halfcar_tune.study.store.storage import StorageSpec

__all__ = ["register"]



def _cmd_run(args: argparse.Namespace) -> int:
    from halfcar_tune.output.folders import report_folder
    from halfcar_tune.study.problem.config import (
        SearchConfig,
        default_study_name,
        resolve_controller,
    )
    from halfcar_tune.study.store.opening import open_or_create_study
    from halfcar_tune.study.store.storage import parse_storage

    # validate everything before the study is touched
    scenario = scenario_arg(args.scenario, notices=sys.stdout)
    parse_storage(args.storage)
    from halfcar_tune.study.yardsticks.yardstick import check_cache

    check_cache()  # a FIFO or a huge file as the bound cache: refused before the search
    controller = resolve_controller(args.controller, scenario)
    name = args.study_name or default_study_name(scenario.name, args.method, args.mode,
                                                 args.comfort, controller)
    config = SearchConfig(scenario=scenario, method=args.method, mode=args.mode,
                          comfort=args.comfort, study_name=name, storage=args.storage,
                          seed=args.seed, jobs=args.jobs, sampler=args.sampler,
                          timeout=args.timeout, trials=args.trials, refine=args.refine,
                          verify=args.verify, controller=controller,
                          gain_refine=args.gain_refine)
    out = report_folder(name, args.out)
    check_writable(out)
    opened = open_or_create_study(config)  # the storage answers, the study matches, or an error
    from optuna.trial import TrialState

    stored = len(opened[0].get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    print(f"study {name} in {args.storage}: {min(stored, args.trials)} of {args.trials} complete "
          f"trials stored, scenario {scenario.name}, method {args.method}, mode {args.mode}, "
          f"sampler {args.sampler}, seed {args.seed}, jobs {args.jobs}, controller {controller}",
          flush=True)
    return _run_and_report(args, config, opened, out)


def say(line: str) -> None:
    """A progress line of the run on stderr, as ``halfcar-tune: LINE``."""
    sys.stderr.write(f"{PROG}: {line}\n")
    sys.stderr.flush()


def _run_and_report(args: argparse.Namespace, config: SearchConfig,
                    opened: tuple[optuna.Study, StorageSpec], out: Path) -> int:
    from tqdm import tqdm

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.output.ladder import ladder_lines, sensor_ladder_lines
    from halfcar_tune.output.study_tables import summary_frame, summary_text, write_study_csvs
    from halfcar_tune.study.engine.runner import measure_run, run_search
    from halfcar_tune.study.engine.search import Progress

    scenario = config.scenario
    bar = tqdm(total=args.trials, unit="trial", dynamic_ncols=True, mininterval=0.2,
               disable=True if args.quiet else None, file=sys.stdout)

    def progress(p: Progress) -> None:
        bar.n = p.complete
        bar.set_postfix_str(f"feasible {p.feasible}, best comfort {p.best_comfort:.4g}"
                            if p.feasible else "no feasible trial yet", refresh=False)
        bar.refresh()

    try:
        run = run_search(config, opened=opened, progress=progress)
    finally:
        bar.close()
    trials_csv, pareto_csv, trials = write_study_csvs(run.result.study, out)
    plant = prepare(scenario)
    summary = summary_frame(trials, plant, args.method, args.comfort)
    summary.attrs["out"] = str(out)  # where a gain design's weights file is
    print(summary_text(summary))
    if scenario.conditions is not None:
        print(f"(on {scenario.name} every objective and x90 / limit above is the worst case over "
              f"its {len(scenario.conditions)} conditions, each design made on the nominal "
              f"{scenario.conditions.names[0]}; handling divides by each condition's own "
              "static tyre deflections; trials.csv has every condition's x90)")
    outcome = measure_run(run, plant, trials, say=say)
    for line in outcome.yardstick:
        print(line)
    if outcome.ladder is not None:
        lad = outcome.ladder
        lines = (sensor_ladder_lines(lad.best, lad.bound, lad.sensors, lad.same_weights_state)
                 if config.controller_kind == "lqg"
                 else ladder_lines(lad.best, lad.bound, lad.direct, comfort=lad.comfort,
                                   table3_bound=lad.table3_bound))
        for line in lines:
            print(line)
    for line in outcome.tally:
        print(line)
    print(f"wrote {trials_csv}")
    print(f"wrote {pareto_csv}")
    if not args.no_report and not outcome.interrupted:
        from halfcar_tune.output.report import build_report

        files = build_report(run.result.study, out, seed=args.seed)
        print(f"wrote {files[1]}")
    for line in outcome.closing:
        print(line)
    return outcome.status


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
                   help="stop starting trials after S seconds; if the study then holds fewer "
                   f"than --trials complete trials, the exit status is {TIMEOUT_STATUS} and the "
                   "last line says 'timed out'")
    p.add_argument("--refine", action=argparse.BooleanOptionalAction, default=True,
                   help="spend the last half of the trials (at most 100) on local SLSQP "
                        "refinement of the front (default: on)")
    p.add_argument("--gain-refine", action=argparse.BooleanOptionalAction, default=True,
                   help="with --refine: one refinement moves the best design's gain itself "
                        "(of an LQG study, its regulator's) and hands it back as weights in "
                        "a weights file "
                        "(docs/search.md); --no-gain-refine keeps every design to the ten "
                        "weights (default: on)")
    p.add_argument("--out", metavar="DIR", help=c.out_help)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-report", action="store_true",
                   help="write the CSV files but not the report")
    p.add_argument("--controller", choices=["state", "lqg"], default=None,
                   help="state: the weights' continuous state-feedback gain; lqg: their "
                        "sampled LQG controller on the scenario's [sensors] (default lqg on "
                        "a scenario with [sensors], else state)")
    p.add_argument("--verify", action=argparse.BooleanOptionalAction, default=True,
                   help="after the search, simulate the front's designs with the car's "
                        "nonlinearities and offer only those that pass (pareto mode, nominal "
                        "scenarios; default: on)")
    p.epilog = ("Exit status: 0 when the study holds the --trials complete trials asked; "
                f"{TIMEOUT_STATUS} when --timeout stopped the search before that; 130 when a "
                "signal (Ctrl-C, SIGINT or SIGTERM, to this process or to a worker) stopped it "
                "before that; 2 on an error. The last line says which, with the count the study "
                "holds; after 3 or 130 the same command continues the study.")
    p.set_defaults(func=_cmd_run)
