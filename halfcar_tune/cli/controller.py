"""``controller``: the sampled LQG controller of one design, exported as JSON and a C
header."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from halfcar_tune.cli._options import PROG, Commands, parse_weights, scenario_arg
from halfcar_tune.errors import ParameterError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["register"]


def _cmd_controller(args: argparse.Namespace) -> int:
    """``controller``: the sampled LQG controller of one design, exported."""
    from halfcar_tune.compute.evaluate import evaluate_design, make_design, prepare
    from halfcar_tune.compute.lqg import check_sample_rate, evaluate_lqg
    from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
    from halfcar_tune.output.controller import write_controller
    from halfcar_tune.study.engine.objectives import lqg_controller, sampled_plant

    method = args.method
    comfort = "raw"
    source: dict[str, object] | None = None
    if args.study_name is not None:
        from halfcar_tune.study.store.opening import load_existing_study, study_scenario
        from halfcar_tune.study.tables.results import row_weights, trials_frame

        if args.trial is None or args.weights:
            raise ParameterError("--study-name needs --trial N (and no --weights)")
        study = load_existing_study(args.study_name, args.storage)
        frame = trials_frame(study)
        rows = frame[frame["number"] == args.trial]
        if rows.empty:
            raise ParameterError(f"--trial: study {args.study_name!r} has no complete trial "
                                 f"{args.trial}")
        row = rows.iloc[0]
        source = _trial_source(args.study_name, args.trial, row, args.allow_infeasible)
        scenario = study_scenario(study)
        if args.scenario is not None:
            scenario = scenario_arg(args.scenario)
        weights = row_weights(row)
        method = str(study.user_attrs.get("method", method))
        comfort = "wk" if study.user_attrs.get("comfort") == "wk" else "raw"
    else:
        if args.trial is not None:
            raise ParameterError("--trial needs --study-name")
        if args.allow_infeasible:
            raise ParameterError("--allow-infeasible needs --study-name and --trial")
        scenario = scenario_arg(args.scenario or "paper-sensors")
        weights = Weights.from_mapping(parse_weights(args.weights or ""),
                                       base=scenario.weights)
    plant = prepare(scenario)
    s = plant.scenario
    if s.sensors is None:
        raise ParameterError(f"scenario {s.name} has no [sensors] block: the controller needs "
                             "sensors, a sample rate and a delay (see docs/sensors.md)")
    check_sample_rate(plant, s.sensors.sample_rate, method)
    d = make_design(plant, method, weights)
    sf = evaluate_design(plant, d).x90
    # the controller the search designs and stores: the weights' problem on the search's
    # sampled plant (the scenario's actuator lag; the Wk filters with the Wk comfort only,
    # whose x90 are otherwise not computed: the Kalman filter's Riccati equation is so
    # ill-conditioned that the model's rounding moves its gain by some 5e-5)
    sp = sampled_plant(plant, comfort == "wk")
    ctrl = lqg_controller(plant, method, weights, sp)
    ev = evaluate_lqg(sp, ctrl)
    files = write_controller(Path(args.out), ctrl, scenario=s.name,
                             weights=weights.as_dict(), x90=ev.x90, source=source)
    print(f"scenario {s.name}, method {method}: LQG on {len(ctrl.inputs)} sensors "
          f"({', '.join(ctrl.inputs)}) at {s.sensors.sample_rate:g} Hz, delay "
          f"{s.sensors.delay_samples} samples, {ctrl.A.shape[0]} controller states, "
          f"spectral radius {ev.spectral_radius:.6f}")
    print(f"{'variable':<10}{'LQG/limit':>11}{'state/limit':>13}{'cost':>8}")
    limits = s.limits.as_dict()
    for v in TABLE3_VARIABLES:
        print(f"{v:<10}{ev.x90[v] / limits[v]:11.3f}{sf[v] / limits[v]:13.3f}"
              f"{ev.x90[v] / sf[v]:8.3f}")
    if files.replaced:
        print(f"replaced the existing {' and '.join(files.replaced)} in {args.out}")
    print(f"wrote {files.json} and {files.header}")
    return 0


def _trial_source(study: str, trial: int, row: pd.Series, allow_infeasible: bool
                  ) -> dict[str, object]:
    """The ``source`` of ``controller.json`` for a trial's row of
    :func:`~halfcar_tune.study.tables.results.trials_frame`, after the checks: a trial that is
    not COMPLETE is refused, an infeasible one too unless ``allow_infeasible`` (then a
    warning says so).

    Raises
    ------
    ParameterError
        The trial is not COMPLETE, or is infeasible without ``allow_infeasible``.
    """
    state = str(row["state"])
    if state != "COMPLETE":
        raise ParameterError(f"--trial: trial {trial} of study {study!r} is {state}, not a "
                             "complete design: nothing exported")
    verified = str(row["verified"]) or None
    feasible = bool(row["feasible"])
    if not feasible:
        why = (f"failed its time-domain verification ({row['verify_reasons']})"
               if verified == "fail" else "breaks a limit of its scenario")
        if not allow_infeasible:
            raise ParameterError(f"--trial: trial {trial} of study {study!r} is infeasible "
                                 f"(it {why}): nothing exported; --allow-infeasible exports "
                                 "it anyway")
        sys.stderr.write(f"{PROG}: warning: trial {trial} of study {study!r} is infeasible "
                         f"(it {why}): exported on --allow-infeasible, recorded as such in "
                         "controller.json\n")
    return {"study": study, "trial": trial, "state": state, "feasible": feasible,
            "verified": verified}


def register(c: Commands) -> None:
    """Add ``controller``."""
    p = c.add("controller", "the sampled LQG controller of one design (sensors, rate and "
                "delay from the scenario's [sensors]) as controller.json and controller.h")
    p.add_argument("--scenario", metavar="NAME|PATH",
                   help=c.scenario_help.replace("(default paper)", "(default paper-sensors; "
                                              "with --study-name, the study's own)"))
    p.add_argument("--method", default="adm", choices=["cm", "adm"],
                   help="cm or adm (default adm; with --study-name, the study's own)")
    p.add_argument("--weights", metavar="NAME=VALUE,...", help=c.weights_help)
    p.add_argument("--study-name", metavar="NAME", help="take the weights of a study's trial")
    p.add_argument("--trial", type=int, metavar="N", help="the trial's number (with "
                   "--study-name)")
    p.add_argument("--allow-infeasible", action="store_true",
                   help="with --study-name: export a complete trial that breaks a limit or "
                   "failed its verification (with a warning; refused otherwise)")
    p.add_argument("--storage", default=c.default_storage, metavar="URL", help=c.storage_help)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_cmd_controller)
