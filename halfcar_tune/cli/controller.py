"""``controller``: the sampled controller of one design (LQG on a scenario's sensors, or a
state feedback at a rate of the user's), exported for an ECU team and a simulation team
(:mod:`halfcar_tune.output.controller`, docs/export.md)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from halfcar_tune.cli._options import PROG, Commands, parse_weights, scenario_arg
from halfcar_tune.errors import ParameterError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["DEFAULT_RATE", "MAX_RATE", "MIN_RATE", "register"]

MIN_RATE = 10.0
"""[Hz]: the slowest state feedback exported (the car's wheel-hop modes are near 10 Hz: a
slower loop is no suspension controller, and its sampled cost would take unbounded work)."""
MAX_RATE = 20000.0
"""[Hz]: the fastest state feedback exported (its checks simulate the car at 4 steps per
sample: 20 kHz is 80,000 steps per second of road)."""

DEFAULT_RATE = 1000.0
"""[Hz]: the rate a state feedback is exported at on a scenario without ``[sensors]`` and
without ``--sample-rate``."""


def _cmd_controller(args: argparse.Namespace) -> int:
    """``controller``: the sampled controller of one design, exported."""
    import numpy as np

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.compute.weighting import GainSpec
    from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
    from halfcar_tune.output.controller import write_controller
    from halfcar_tune.output.export import FLOAT32_TARGET, LOOP_SECONDS, build_export

    if args.seed < 0:
        raise ParameterError(f"--seed must be a whole number >= 0, got {args.seed}")
    if not str(args.out).strip():
        raise ParameterError("--out must name a folder, got an empty name")
    method = args.method
    comfort = "raw"
    source: dict[str, object] | None = None
    spec: Weights | GainSpec
    if args.study_name is not None:
        from halfcar_tune.study.store.opening import load_existing_study, study_scenario
        from halfcar_tune.study.tables.results import row_design, trials_frame

        if args.trial is None or args.weights or args.weights_file:
            raise ParameterError("--study-name needs --trial N (and no --weights or "
                                 "--weights-file)")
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
        spec = row_design(row)
        method = str(study.user_attrs.get("method", method))
        comfort = "wk" if study.user_attrs.get("comfort") == "wk" else "raw"
    else:
        if args.trial is not None:
            raise ParameterError("--trial needs --study-name")
        if args.allow_infeasible:
            raise ParameterError("--allow-infeasible needs --study-name and --trial")
        scenario = scenario_arg(args.scenario or "paper-sensors")
        if args.weights_file is not None:
            from halfcar_tune.output.weights_file import read_weights_file

            if args.weights:
                raise ParameterError("give either --weights or --weights-file, not both")
            spec = read_weights_file(args.weights_file, prepare(scenario).car)
        else:
            spec = Weights.from_mapping(parse_weights(args.weights or ""),
                                        base=scenario.weights)
    plant = prepare(scenario)
    s = plant.scenario
    lqg = s.sensors is not None and (isinstance(spec, Weights) or spec.controller == "lqg")
    if isinstance(spec, GainSpec) and spec.controller == "lqg" and s.sensors is None:
        raise ParameterError(f"the design is an LQG regulator gain; scenario {s.name} has no "
                             "[sensors] to run it on")
    if lqg:
        sp, ctrl, x90, radius = _lqg(args, plant, method, spec, comfort)
    else:
        sp, ctrl, x90, radius = _state_feedback(args, plant, method, spec)
    sf = _continuous_x90(plant, method, spec)
    about: dict[str, object] = {"method": method, "comfort": comfort}
    if lqg:
        about["speed"] = s.road.speed  # [m/s]: the table speed of this set
    violated: list[str] = []
    if source is None:  # a design given directly: its standing against the scenario's limits
        violated = _violated(plant, method, spec, comfort, lqg)
        about.update(feasible=not violated, violated=violated)
    if isinstance(spec, GainSpec):
        about.update(spec.to_record(), weighting="gain")
    else:
        about.update(weighting="bryson", weights=spec.as_dict())
    ex = build_export(plant, sp, ctrl, kind="lqg" if lqg else "state_feedback", design=about,
                      source=source, x90=x90, spectral_radius=radius,
                      rng=np.random.default_rng(args.seed))
    from halfcar_tune.output.schedule_file import remove_schedule

    # an earlier export's index names another design's folders: gone before any of them is
    # written (a write that fails half way leaves no index that claims a table)
    stale, kept = remove_schedule(Path(args.out))
    files = write_controller(Path(args.out), ex, precision=args.precision,
                             prefix="lqg" if lqg else "sf", fmu=not args.no_fmu)
    schedule = (_write_schedule(args, plant, method, spec, comfort, about, source)
                if lqg and not args.no_schedule else [])
    law = ex.law
    what = (f"LQG on {len(law.inputs)} sensors ({', '.join(law.inputs)})" if lqg else
            f"state feedback on the {len(law.inputs)} states")
    states = (f"{law.states} controller states ({law.realisation} realisation)" if law.states
              else "no controller state")
    d = law.delay_samples
    print(f"scenario {s.name}, method {method}: {what} at {1 / law.sample_time:g} Hz, delay "
          f"{d} sample{'' if d == 1 else 's'}, {states}, spectral radius {radius:.6f}")
    head = "LQG/limit" if lqg else "sampled/limit"
    print(f"{'variable':<10}{head:>14}{'state/limit':>13}{'cost':>8}")
    limits = s.limits.as_dict()
    for v in TABLE3_VARIABLES:
        print(f"{v:<10}{x90[v] / limits[v]:14.3f}{sf[v] / limits[v]:13.3f}"
              f"{x90[v] / sf[v]:8.3f}")
    p = ex.precision
    fed = ", the state fed the command applied (anti-windup)" if law.states else ""
    print(f"clip at {law.max_force[0]:g} / {law.max_force[1]:g} N{fed}; demand above the clip "
          f"on the verification roads {100 * p.saturated:.2f} % of {p.samples} samples")
    print(f"word length: in float32 the exported form errs by {max(p.loop_float32):.2g} N in "
          f"closed loop ({LOOP_SECONDS:g} s of random road) and {max(p.float32):.2g} N "
          "replaying the "
          f"verification roads' sensors (float64: {max(p.loop_float64):.2g} N, "
          f"{max(p.float64):.2g} N; the design's own form in float32: "
          f"{max(p.design_float32):.2g} N)")
    if not p.controller_stable:
        sys.stderr.write(f"{PROG}: warning: the controller on its own is unstable (spectral "
                         f"radius {p.controller_radius:.4g}): it has no balanced form, a "
                         "replay of it drifts without bound, and a sensor that drops out "
                         "leaves its command growing; use it in double precision only\n")
    elif max(p.loop_float32) > FLOAT32_TARGET and args.precision == "float32":
        sys.stderr.write(f"{PROG}: warning: in float32 this controller errs by "
                         f"{max(p.loop_float32):.2g} N in closed loop, above "
                         f"{FLOAT32_TARGET:g} N\n")
    if violated:
        sys.stderr.write(f"{PROG}: warning: this design breaks limits of scenario {s.name} "
                         f"({', '.join(violated)}): exported as asked, recorded in "
                         "controller.json's design\n")
    if files.replaced:
        print(f"replaced the existing {', '.join(files.replaced)} in {args.out}")
    if files.removed:
        print(f"removed the earlier export's {', '.join(files.removed)} from {args.out}: not "
              "this design's")
    for why in files.skipped:
        sys.stderr.write(f"{PROG}: warning: not written: {why}\n")
    print(f"wrote {', '.join(str(f) for f in files.written)}")
    if schedule:
        from halfcar_tune.model.schedule import SCHEDULE_STEP
        from halfcar_tune.output.schedule_file import SCHEDULE_NAME

        print(f"wrote the speed schedule: {len(schedule)} controllers, {schedule[0]:g} to "
              f"{schedule[-1]:g} m/s in steps of {SCHEDULE_STEP:g} m/s (the car runs the "
              f"one of the table speed nearest its own), {Path(args.out) / SCHEDULE_NAME} "
              "and speed-<v>/ beside this set (docs/export.md)")
    if stale:
        from halfcar_tune.output.schedule_file import speed_folder

        rewritten = {"schedule.json"} | {f"{speed_folder(v)}/" for v in schedule}
        removed = [n for n in stale if not (schedule and n in rewritten)]
        if removed:
            print(f"removed the earlier export's {', '.join(removed)} from {args.out}: not "
                  "this design's")
    for why in kept:
        sys.stderr.write(f"{PROG}: warning: left the earlier export's {why} in {args.out}\n")
    if lqg and not schedule:
        sys.stderr.write(f"{PROG}: warning: --no-schedule: this controller is designed for "
                         f"{s.road.speed:g} m/s alone; the verification of an LQG design runs "
                         "each car with the controller of its table speed (docs/export.md)\n")
    return 0


def _write_schedule(args: argparse.Namespace, plant: Any, method: str, spec: Any,
                    comfort: str, about: dict[str, object], source: dict[str, object] | None
                    ) -> list[float]:
    """Write each other table speed's set into ``speed-<v>/`` of ``--out`` and the index
    ``schedule.json`` (:mod:`halfcar_tune.model.schedule`); return the table's speeds."""
    import numpy as np

    from halfcar_tune.compute.lqg_statistics import evaluate_lqg
    from halfcar_tune.compute.tolerance import TOLERANCES
    from halfcar_tune.errors import OutputError
    from halfcar_tune.model.schedule import schedule_speeds
    from halfcar_tune.output.controller import write_controller
    from halfcar_tune.output.export import build_export
    from halfcar_tune.output.schedule_file import speed_folder, write_schedule
    from halfcar_tune.study.problem.objectives import (
        lqg_controller,
        plant_at_speed,
        sampled_plant,
    )

    s = plant.scenario
    nominal = s.road.speed
    span = [*TOLERANCES.speed, nominal]
    if s.conditions is not None:  # the operating conditions' speeds too
        span += [v for c in s.conditions.conditions for k, v in c.road if k == "speed"]
    speeds = sorted(set(schedule_speeds(nominal, min(span), max(span))) | {nominal})
    design = {k: v for k, v in about.items() if k not in ("feasible", "violated")}
    for v in speeds:
        if v == nominal:
            continue
        target = Path(args.out) / speed_folder(v)
        if target.is_symlink():
            raise OutputError(f"{target} is a symbolic link: the controller is never written "
                              "through one (remove it, or choose another --out)")
        p = plant_at_speed(plant, v)
        sp = sampled_plant(p, comfort == "wk")
        ctrl = lqg_controller(p, method, spec, sp)
        ev = evaluate_lqg(sp, ctrl)
        ex = build_export(p, sp, ctrl, kind="lqg", design={**design, "speed": v},
                          source=source, x90=ev.x90, spectral_radius=ev.spectral_radius,
                          rng=np.random.default_rng(args.seed))
        files = write_controller(target, ex, precision=args.precision, prefix="lqg",
                                 fmu=not args.no_fmu)
        for why in files.skipped:
            sys.stderr.write(f"{PROG}: warning: not written in {target.name}: {why}\n")
    write_schedule(Path(args.out), nominal, speeds)
    return speeds


def _violated(plant: Any, method: str, spec: Any, comfort: str, lqg: bool) -> list[str]:
    """The constraints above zero of a design given directly, measured as a trial of the
    scenario would be (empty: it meets every limit)."""
    from halfcar_tune.errors import HalfcarError
    from halfcar_tune.study.problem.objectives import measure

    try:
        m = measure(plant, method, spec, comfort=comfort, controller="lqg" if lqg else "state")
    except HalfcarError as exc:
        return [f"not measurable: {exc}"]
    return sorted(k for k, v in m.constraints.items() if v > 0)


def _continuous_x90(plant: Any, method: str, spec: Any) -> dict[str, float]:
    """The x90 of the design as a continuous state feedback (the table's ``state``
    column): of the weights, or of the gain (an LQG regulator gain applied to the whole
    state, NaN where that loop is not stable)."""
    from halfcar_tune.compute.evaluate import evaluate_design
    from halfcar_tune.errors import HalfcarError
    from halfcar_tune.study.problem.design_spec import as_state_feedback
    from halfcar_tune.study.problem.objectives import design

    try:
        return dict(evaluate_design(plant, design(plant, method, as_state_feedback(spec))).x90)
    except HalfcarError:
        return {v: math.nan for v in plant.scenario.limits.as_dict()}


def _lqg(args: argparse.Namespace, plant: Any, method: str, weights: Any, comfort: str
         ) -> tuple[Any, Any, dict[str, float], float]:
    """The sampled plant, LQG controller, x90 and spectral radius of ``weights``."""
    from halfcar_tune.compute.lqg import check_sample_rate
    from halfcar_tune.compute.lqg_statistics import evaluate_lqg
    from halfcar_tune.study.problem.objectives import lqg_controller, sampled_plant

    s = plant.scenario
    if args.sample_rate is not None or args.delay_samples is not None:
        raise ParameterError(f"--sample-rate and --delay-samples are for a state feedback; "
                             f"the LQG controller of {s.name} runs at its [sensors] rate")
    check_sample_rate(plant, s.sensors.sample_rate, method)
    # the controller the search designs and stores: the weights' problem on the search's
    # sampled plant (the scenario's actuator lag; the Wk filters with the Wk comfort only,
    # whose x90 are otherwise not computed: the Kalman filter's Riccati equation is so
    # ill-conditioned that the model's rounding moves its gain by some 5e-5)
    sp = sampled_plant(plant, comfort == "wk")
    ctrl = lqg_controller(plant, method, weights, sp)
    ev = evaluate_lqg(sp, ctrl)
    return sp, ctrl, ev.x90, ev.spectral_radius


def _state_feedback(args: argparse.Namespace, plant: Any, method: str, spec: Any
                    ) -> tuple[Any, Any, dict[str, float], float]:
    """The sampled plant (the states measured), the sampled state feedback of ``spec``'s
    gain, its x90 and spectral radius, at ``--sample-rate`` with ``--delay-samples``."""
    from halfcar_tune.compute.lqg_statistics import evaluate_lqg
    from halfcar_tune.compute.sampled import sample_plant
    from halfcar_tune.compute.sampled_gain import state_feedback_controller, state_measurements
    from halfcar_tune.model.sensors import MAX_DELAY_SAMPLES
    from halfcar_tune.study.problem.objectives import design

    s = plant.scenario
    if method == "passive":
        raise ParameterError("--method passive has no controller to export")
    fs = args.sample_rate
    if fs is None:
        fs = s.sensors.sample_rate if s.sensors is not None else DEFAULT_RATE
    if not (MIN_RATE <= fs <= MAX_RATE):  # NaN fails too
        raise ParameterError(f"--sample-rate must be within {MIN_RATE:g} to {MAX_RATE:g} Hz, "
                             f"got {fs:g}")
    d = args.delay_samples
    if d is None:
        d = s.sensors.delay_samples if s.sensors is not None else 0
    if not 0 <= d <= MAX_DELAY_SAMPLES:
        raise ParameterError(f"--delay-samples must be within 0..{MAX_DELAY_SAMPLES}, got {d}")
    K = design(plant, method, spec).K
    sp = sample_plant(plant, state_measurements(plant), sample_rate=fs, delay_samples=d,
                      actuator_bandwidth=s.actuator.bandwidth, wk=False)
    ctrl = state_feedback_controller(sp, K)
    ev = evaluate_lqg(sp, ctrl)
    return sp, ctrl, ev.x90, ev.spectral_radius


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
    p = c.add("controller", "the sampled controller of one design (LQG on the scenario's "
                "[sensors], or a state feedback at --sample-rate) as controller.json, "
                "controller.h, test vectors, controller.mat and controller.fmu")
    p.add_argument("--scenario", metavar="NAME|PATH",
                   help=c.scenario_help.replace("(default paper)", "(default paper-sensors; "
                                              "with --study-name, the study's own)"))
    p.add_argument("--method", default="adm", choices=["cm", "adm"],
                   help="cm or adm (default adm; with --study-name, the study's own)")
    p.add_argument("--weights", metavar="NAME=VALUE,...", help=c.weights_help)
    p.add_argument("--weights-file", metavar="PATH", help="a gain design's weights file "
                   "(weights/trial-<n>.json of a run): exported as a state feedback")
    p.add_argument("--study-name", metavar="NAME", help="take the design of a study's trial")
    p.add_argument("--trial", type=int, metavar="N", help="the trial's number (with "
                   "--study-name)")
    p.add_argument("--allow-infeasible", action="store_true",
                   help="with --study-name: export a complete trial that breaks a limit or "
                   "failed its verification (with a warning; refused otherwise)")
    p.add_argument("--sample-rate", type=float, metavar="HZ", help="state feedback: the "
                   "rate it runs at (default the scenario's [sensors] rate, or 1000 Hz)")
    p.add_argument("--delay-samples", type=int, metavar="N", help="state feedback: whole "
                   "samples from reading the state to the command acting (default the "
                   "scenario's [sensors] delay, 0 without)")
    p.add_argument("--precision", default="float64", choices=["float64", "float32"],
                   help="the C header's arithmetic: double (default) or float")
    p.add_argument("--no-fmu", action="store_true", help="do not build controller.fmu "
                   "(it needs a C compiler)")
    p.add_argument("--no-schedule", action="store_true", help="LQG: write the nominal "
                   "speed's controller alone, not the speed schedule (speed-<v>/ and "
                   "schedule.json)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the random "
                   "road and sensor noise of the export's checks (default 0)")
    p.add_argument("--storage", default=c.default_storage, metavar="URL", help=c.storage_help)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_cmd_controller)
