"""``verify``: the time-domain check of one design on the nonlinear car; exit status 0
when it passes, :data:`VERIFY_FAILED_STATUS` when it fails."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from halfcar_tune.cli._options import (
    Commands,
    parse_weights,
    positive_number,
    scenario_arg,
    seed_number,
    whole_number,
)
from halfcar_tune.errors import ParameterError

if TYPE_CHECKING:
    from halfcar_tune.compute.evaluate import Plant

__all__ = ["VERIFY_FAILED_STATUS", "register"]


VERIFY_FAILED_STATUS = 1
"""Exit status of ``verify`` when the design fails the verification (2 stays a user error)."""


def _number_within(least: float | None, most: float, unit: str, *, zero: bool = False
                   ) -> Callable[[str], float]:
    """An argparse type: a number from ``least`` to ``most`` [``unit``] (``least`` None: above
    zero, or from zero with ``zero``)."""
    def parse(text: str) -> float:
        if not zero:
            v = positive_number(text)
        else:
            try:
                v = float(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
            if not (v >= 0 and math.isfinite(v)):
                raise argparse.ArgumentTypeError(f"must be zero or positive and finite, got "
                                                 f"{text}")
        if least is not None and not least <= v <= most:
            raise argparse.ArgumentTypeError(f"must be from {least:g} to {most:g} {unit}, got "
                                             f"{text}")
        if v > most:
            raise argparse.ArgumentTypeError(f"must be at most {most:g} {unit}, got {text}")
        return v

    return parse


def _duration(text: str) -> float:
    """``--duration``: within :data:`~halfcar_tune.study.verification.verify.DURATION_RANGE`."""
    from halfcar_tune.study.verification.verify import DURATION_RANGE

    return _number_within(*DURATION_RANGE, "s")(text)


def _whole_within(least: int, most_name: str) -> Callable[[str], int]:
    """An option's parser: a whole number from ``least`` to the constant ``most_name`` of
    :mod:`~halfcar_tune.study.verification.verify` (read when the option is parsed: the
    module is not imported at start-up)."""
    def parse(text: str) -> int:
        from halfcar_tune.study.verification import verify

        most = getattr(verify, most_name)
        v = whole_number(least)(text)
        if v > most:
            raise argparse.ArgumentTypeError(f"must be from {least} to {most}, got {v}")
        return v

    return parse


_realisations = _whole_within(2, "MAX_REALISATIONS")
"""``--realisations``: from 2 to ``verify.MAX_REALISATIONS``."""
_model_draws = _whole_within(0, "MAX_MODEL_DRAWS")
"""``--model-draws``: from 0 to ``verify.MAX_MODEL_DRAWS``."""


def _event_option(name: str) -> Callable[[str], float]:
    """The argparse type of ``--event-height``, ``--event-length`` or ``--event-speed``: the
    physical range of :class:`~halfcar_tune.model.events.RoadEvent`."""
    from halfcar_tune.model.events import MAX_EVENT_HEIGHT, MAX_EVENT_LENGTH, SPEED_RANGE

    if name == "speed":
        return _number_within(*SPEED_RANGE, "m/s")
    if name == "length":  # 0 is a sharp step (refused for the other kinds by RoadEvent)
        return _number_within(None, MAX_EVENT_LENGTH, "m", zero=True)
    return _number_within(None, MAX_EVENT_HEIGHT, "m")


def _verify_design_of(args: argparse.Namespace) -> tuple[Plant, Any, str, str, Any]:
    """The plant, the method, a label, the controller kind and the weights of the design
    ``verify`` was given."""
    from halfcar_tune.compute.evaluate import make_design, prepare
    from halfcar_tune.compute.weighting import GainSpec
    from halfcar_tune.errors import StudyError
    from halfcar_tune.model.scenario import Weights
    from halfcar_tune.study.problem.design_spec import trial_spec

    if args.study_name is not None:
        if args.weights or args.weights_file:
            raise ParameterError("give either --weights (or --weights-file) or --study-name "
                                 "with --trial, not both")
        if args.trial is None:
            raise ParameterError("--study-name needs --trial N (the trial number to verify)")
        from halfcar_tune.study.store.opening import (
            load_existing_study,
            study_controller,
            study_hardware_scenario,
        )

        if args.scenario is not None:
            raise ParameterError("give either --scenario or --study-name, not both: a study's "
                                 "trial is verified on the study's own car and hardware")
        study = load_existing_study(args.study_name, args.storage)
        stored_controller: str | None = study_controller(study)
        trials = [t for t in study.get_trials(deepcopy=False) if t.number == args.trial]
        if not trials:
            raise ParameterError(f"--trial: study {args.study_name!r} has no trial {args.trial} "
                                 "with weights")
        try:
            weights = trial_spec(trials[0])
        except StudyError:
            raise ParameterError(f"--trial: study {args.study_name!r} has no trial "
                                 f"{args.trial} with weights") from None
        # the study's own [actuator] and [stops], recorded in its identity (or a refusal)
        plant = prepare(study_hardware_scenario(study))
        method = str(study.user_attrs.get("method", args.method or "adm"))
        label = f"{args.study_name} trial {args.trial} ({method})"
    else:
        if args.trial is not None:
            raise ParameterError("--trial needs --study-name")
        plant = prepare(scenario_arg(args.scenario or "paper"))
        method = args.method or "adm"
        if args.weights_file is not None:
            from halfcar_tune.output.weights_file import read_weights_file

            if args.weights:
                raise ParameterError("give either --weights or --weights-file, not both")
            weights = read_weights_file(args.weights_file, plant.car)
            label = f"gain of {args.weights_file}"
        else:
            weights = Weights.from_mapping(parse_weights(args.weights or ""),
                                           base=plant.scenario.weights)
            label = f"{method} " + ("given weights" if args.weights else "scenario weights")
        stored_controller = None
    if plant.scenario.conditions is not None:
        raise ParameterError("verify: a scenario with [[conditions]] is not supported yet; "
                             "verify the design on one condition's scenario")
    if method not in ("cm", "adm"):
        raise ParameterError(f"--method must be cm or adm, got {method!r}")
    from halfcar_tune.study.problem.config import resolve_controller

    given = args.controller or stored_controller
    if given is None and isinstance(weights, GainSpec):
        given = weights.controller  # a gain is the controller it was found for
    controller = resolve_controller(given, plant.scenario)
    if isinstance(weights, GainSpec):
        if (controller == "lqg") != (weights.controller == "lqg"):
            raise ParameterError(f"verify: the design is a {weights.controller} gain; give "
                                 f"--controller {weights.controller}")
    else:
        make_design(plant, method, weights)  # a design that cannot be made is refused here
    return plant, method, label, controller, weights


def _cmd_verify(args: argparse.Namespace) -> int:
    import numpy as np

    from halfcar_tune.compute.evaluate import make_design
    from halfcar_tune.compute.tolerance import TOLERANCES
    from halfcar_tune.compute.weighting import GainSpec
    from halfcar_tune.model.events import RoadEvent
    from halfcar_tune.study.verification.verify import (
        DEFAULT_EVENTS,
        VerifySettings,
        verify_controller,
        verify_design,
    )

    if args.no_events and (args.event or args.event_height is not None
                           or args.event_length is not None or args.event_speed is not None):
        raise ParameterError("verify: give either --no-events or --event, not both")
    events: tuple[RoadEvent, ...] = () if args.no_events else DEFAULT_EVENTS
    if args.event:  # checked before the design is made
        events = tuple(RoadEvent(k, height=args.event_height, length=args.event_length,
                                 speed=args.event_speed) for k in args.event)
    plant, method, label, controller, weights = _verify_design_of(args)
    rng = np.random.default_rng(args.seed)
    settings = VerifySettings(realisations=args.realisations, duration=args.duration,
                              events=events,
                              model_draws=None if args.no_tolerances else args.model_draws)
    if controller == "lqg":
        from halfcar_tune.study.problem.objectives import (
            lqg_controller,
            sampled_plant,
            speed_schedule,
        )

        sp = sampled_plant(plant)
        ctrl = lqg_controller(plant, method, weights, sp)
        label += f", the sampled LQG controller of its {len(sp.meas.names)} sensors"
        v = verify_controller(plant, ctrl, sp, rng=rng, label=label, settings=settings,
                              schedule=speed_schedule(plant, method, weights))
    else:
        K = weights.K if isinstance(weights, GainSpec) else make_design(plant, method,
                                                                         weights).K
        v = verify_design(plant, K, rng=rng, label=label, settings=settings)
    if args.json:  # NaN (a diverged simulation's figures) is null: JSON has no NaN
        print(json.dumps(v.to_dict(), indent=2, allow_nan=False))
        return 0 if v.passes else VERIFY_FAILED_STATUS
    u = v.units
    print(f"verify {label} on scenario {plant.scenario.name}: {v.realisations} road "
          f"realisations of {v.duration:g} s, step {v.dt * 1e3:.3g} ms; actuator limit "
          f"{v.max_force[0]:g} / {v.max_force[1]:g} N")
    print(f"{'response':<12}{'linear x90':>12}{'simulated':>12}{'ci 95%':>10}  {'unit':<7}"
          f"{'limit':>8}")
    for name in (*v.linear_x90, "f1_cmd", "f2_cmd"):
        base = name.removesuffix("_cmd")
        lin = v.linear_x90.get(base, math.nan)
        lim = v.limits.get(base)
        lim_s = f"{lim:8.4g}" if lim is not None and name not in ("f1", "f2") else ""
        print(f"{name:<12}{lin:12.4g}{v.simulated_x90[name]:12.4g}{v.ci[name]:10.2g}  "
              f"{u[name]:<7}{lim_s}")
    print("(x90: 90 % bound of |y|; f1, f2 the forces exerted, f1_cmd, f2_cmd the commands "
          "-K x that the force limits are checked on)")
    print(f"saturated: f1 {100 * v.saturated_fraction['f1']:.3g} %, f2 "
          f"{100 * v.saturated_fraction['f2']:.3g} %; lift-off: front "
          f"{100 * v.lift_off_fraction['tyre1']:.3g} %, rear "
          f"{100 * v.lift_off_fraction['tyre2']:.3g} %; end-stop hits: front "
          f"{v.stop_hits['stop1']}, rear {v.stop_hits['stop2']}")
    for seat, m in v.seats.items():
        print(f"ISO 2631-1 {seat}: a_w {m.rms:.4g} m/s^2, crest factor {m.crest_factor:.3g}, "
              f"VDV {m.vdv:.4g} m/s^1.75")
    for e in v.events:
        settle = ("not settled" if e.settling_time is None
                  else f"settles in {e.settling_time:.3g} s")
        print(f"event {e.event.label()} at {e.speed:g} m/s: peak seat acc "
              f"{e.peaks['xp1_acc']:.3g} / {e.peaks['xp2_acc']:.3g} m/s^2, peak force "
              f"{e.peaks['f1']:.4g} / {e.peaks['f2']:.4g} N, {settle}, steady force "
              f"{e.steady_force[0]:.4g} / {e.steady_force[1]:.4g} N"
              + (", DIVERGED" if e.diverged else ", LIMIT CYCLE" if e.limit_cycle else ""))
    if v.robustness is not None:
        from halfcar_tune.study.verification.robust_verdict import robustness_line

        print(robustness_line(v.robustness))
    if v.tolerance is not None:
        sched = ("; the LQG controller of the table speed nearest the car's (steps of 1 m/s, "
                 "as `controller` exports it)" if v.tolerance.scheduled else "")
        print(f"tolerances (actuator gain {TOLERANCES.actuator_gain[0]:g}-"
              f"{TOLERANCES.actuator_gain[1]:g} at the six corners and "
              f"{settings.model_draws} cars drawn with seed {args.seed}: gains, sensor scale "
              f"+-5 %, masses +-10 %, springs "
              f"+-15 %, speed {TOLERANCES.speed[0]:g}-{TOLERANCES.speed[1]:g} m/s; the "
              f"exact linear loop{sched}): {v.tolerance.summary()}")
    elif settings.model_draws is not None:
        print("tolerances not checked: a state gain with an actuator lag (its loop is not "
              "the continuous one the check runs; docs/robust-loop.md)")
    said = v.event_verdict()
    if v.passes:
        if v.unsettled:
            said = ("after every event no limit cycle and no steady force above the "
                    f"actuator's maximum, but {said}")
        cars = "; on every car within the tolerances" if v.tolerance is not None else ""
        print(f"passes: every Table 3 limit holds in simulation{cars}"
              f"{'; ' + said if said else ''}")
        return 0
    print("FAILS:")
    for r in v.reasons:
        print(f"  - {r}")
    if v.unsettled:
        print(f"  (and {said})")
    return VERIFY_FAILED_STATUS


def register(c: Commands) -> None:
    """Add ``verify``."""
    p = c.add("verify", "time-domain check of one design on the car with its nonlinearities "
                "(actuator saturation and lag, tyre lift-off, end-stops) on random roads and road "
                "events; exit status 0 when it passes, 1 when it fails, 2 on bad input")
    p.add_argument("--scenario", metavar="NAME|PATH",
                   help=c.scenario_help + "; not with --study-name, whose trial is verified on "
                   "the study's own car, [actuator] and [stops]")
    p.add_argument("--method", choices=["cm", "adm"],
                   help="the design (default adm; with --study-name, the study's own)")
    p.add_argument("--weights", metavar="NAME=VALUE,...", help=c.weights_help)
    p.add_argument("--weights-file", metavar="FILE", default=None,
                   help="a weights file (a gain design's weights/trial-<n>.json beside a "
                        "run's trials.csv, or a full Q, R, N weighting: docs/search.md) "
                        "instead of --weights")
    p.add_argument("--controller", choices=["state", "lqg"], default=None,
                   help="state: the weights' continuous state-feedback gain; lqg: their "
                        "sampled LQG controller of the scenario's [sensors], run as on the car "
                        "(default lqg on a scenario with [sensors], or the study's own)")
    p.add_argument("--study-name", metavar="NAME", help="verify a trial of this study")
    p.add_argument("--trial", type=whole_number(0), metavar="N",
                   help="the trial number, with --study-name")
    p.add_argument("--storage", default=c.default_storage, metavar="URL", help=c.storage_help)
    p.add_argument("--seed", type=seed_number, default=0, metavar="N",
                   help="seed of the road realisations, a whole number >= 0 (default 0)")
    p.add_argument("--realisations", type=_realisations, default=12, metavar="N",
                   help="independent road realisations, from 2 to 1000 (default 12)")
    p.add_argument("--model-draws", type=_model_draws, default=20, metavar="N",
                   help="cars drawn within the tolerances (actuator gain 0.7-1.4, sensor scale "
                   "+-5 %%, masses +-10 %%, springs +-15 %%, speed 15-25 m/s), seeded by --seed, "
                   "checked beside the six actuator-gain corners on the exact linear loop; a "
                   "car it fails on fails the design (default 20; 0: the corners only)")
    p.add_argument("--no-tolerances", action="store_true",
                   help="skip the tolerance check (the nominal car only)")
    p.add_argument("--duration", type=_duration, default=600.0, metavar="S",
                   help="seconds of each realisation after a 10 s start-up, from 1 to 3600 "
                   "(default 600: the 95 %% confidence half-width of every x90 below 2 %%)")
    p.add_argument("--event", action="append", choices=["bump", "pothole", "step", "ramp"],
                   help="a road event, repeatable (default: all four with their default sizes, "
                   "docs/verification.md)")
    p.add_argument("--event-height", type=_event_option("height"), metavar="M",
                   help="height (pothole: depth) of the --event ones [m], above 0 and at most "
                   "0.5 (default 0.05)")
    p.add_argument("--event-length", type=_event_option("length"), metavar="M",
                   help="length of the --event ones [m], at most 100; 0 only for a sharp step "
                   "(default: bump and pothole 0.5, step 0, ramp 2)")
    p.add_argument("--event-speed", type=_event_option("speed"), metavar="M/S",
                   help="speed over the --event ones [m/s], from 1 to 100 (default: the "
                   "scenario's)")
    p.add_argument("--no-events", action="store_true",
                   help="the random road only (not with --event)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (design, linear_x90, simulated_x90, ci, "
                   "saturated_fraction, lift_off_fraction, stop_hits, stop_fraction, seats, "
                   "events, passes, reasons, limits, max_force, settings, units); a figure a "
                   "diverged simulation has no value of is null")
    p.set_defaults(func=_cmd_verify)
