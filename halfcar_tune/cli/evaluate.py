"""``evaluate``: the x90 of every response of one design against the Table 3 limits,
on the nominal scenario or on each of its operating conditions."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import TYPE_CHECKING, Any

from halfcar_tune.cli._options import PROG, Commands, parse_weights, scenario_arg
from halfcar_tune.errors import ParameterError

if TYPE_CHECKING:
    from halfcar_tune.compute.evaluate import Plant

__all__ = ["register"]


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from halfcar_tune.compute.augmented import UNITS
    from halfcar_tune.compute.evaluate import evaluate_design, prepare
    from halfcar_tune.model.scenario import Weights
    from halfcar_tune.model.vehicle import INPUTS, STATES

    plant = prepare(scenario_arg(args.scenario, notices=sys.stderr if args.json else sys.stdout))
    s = plant.scenario
    weights: Any = Weights.from_mapping(parse_weights(args.weights or ""), base=s.weights)
    if args.weights_file is not None:
        weights = _weights_file(args, plant)
    if args.method == "passive" and args.weights:
        sys.stderr.write(f"{PROG}: warning: --method passive has no controller and ignores "
                         "--weights\n")
    if args.method == "passive":
        if args.controller is not None:
            raise ParameterError("--controller: --method passive has no controller")
        controller = "passive"
    else:
        from halfcar_tune.study.problem.config import resolve_controller

        # a weights file's gain is the controller it was found for
        given = args.controller or getattr(weights, "controller", None)
        controller = resolve_controller(given, s)
    if s.conditions is not None:
        return _evaluate_conditions(args, plant, weights)
    if controller == "lqg":
        return _evaluate_lqg(args, plant, weights)
    ev = evaluate_design(plant, _design(plant, args.method, weights))
    limits = s.limits.as_dict()
    robust = None
    if controller != "passive":
        from halfcar_tune.compute.robustness import state_feedback_robustness

        robust = state_feedback_robustness(plant.car, ev.design.K,
                                           actuator_bandwidth=s.actuator.bandwidth)
    if args.json:
        print(json.dumps({
            "scenario": s.name,
            "method": args.method,
            "controller": controller,
            **_weights_json(args, weights),
            "units": dict(UNITS),
            "x90": ev.x90,
            "limits": limits,
            "ratios": {v: ev.x90[v] / lim for v, lim in limits.items()},
            "gain": {"rows": list(INPUTS), "columns": list(STATES),
                     "units": [_gain_unit(c) for c in STATES],
                     "values": ev.design.K.tolist()},
            **_robust_json(robust, s),
        }, indent=2, allow_nan=False))
        return 0
    print(f"scenario {s.name}, method {args.method}, road sigma {s.road.std * 1e3:.3g} mm, "
          f"Gd(n0) {s.road.gd_n0:.4g} m^3, V {s.road.speed:g} m/s")
    if s.sensors is not None:  # the scenario has two controllers: say which this is
        print("controller: " + ("none (the passive car)" if controller == "passive" else
                                "continuous state feedback u = -K x (every state measured, "
                                "no sampling, no delay); --controller lqg evaluates the "
                                "sampled LQG controller of the scenario's [sensors]"))
    _x90_table(ev.x90, limits)
    print(f"spectral abscissa {ev.spectral_abscissa:.4g} 1/s")
    _robust_text(robust, s)
    return 0


def _weights_file(args: argparse.Namespace, plant: Any) -> Any:
    """The gain design of ``--weights-file`` (with the options it cannot go with refused)."""
    from halfcar_tune.output.weights_file import read_weights_file

    if args.weights:
        raise ParameterError("give either --weights or --weights-file, not both")
    if args.method == "passive":
        raise ParameterError("--weights-file: --method passive has no controller")
    spec = read_weights_file(args.weights_file, plant.car)
    if args.controller is not None and args.controller != spec.controller:
        raise ParameterError(f"--weights-file: the file's gain is a {spec.controller} "
                             f"design; --controller {args.controller} cannot run it")
    return spec


def _design(plant: Any, method: str, weights: Any) -> Any:
    """The design of ``method`` and ``weights`` (ten weights, or a weights file's gain)."""
    from halfcar_tune.study.problem.objectives import design

    return design(plant, method, weights)


def _weights_json(args: argparse.Namespace, weights: Any) -> dict[str, Any]:
    """The ``weights`` key of ``--json`` (and ``weights_file`` for a file's weighting)."""
    if args.weights_file is not None:
        return {"weights": None, "weights_file": str(args.weights_file)}
    return {"weights": weights.as_dict()}


def _robust_json(m: Any, s: Any) -> dict[str, Any]:
    """The ``robustness`` and ``robustness_reasons`` keys of ``evaluate --json`` (none for
    the passive car)."""
    if m is None:
        return {}
    from halfcar_tune.study.verification.robust_verdict import robustness_reasons

    return {"robustness": m.to_dict(),
            "robustness_reasons": list(robustness_reasons(m, s.robustness))}


def _robust_text(m: Any, s: Any) -> None:
    """The robustness line and the verdict on the scenario's ``[robustness]`` limits."""
    if m is None:
        return
    from halfcar_tune.study.verification.robust_verdict import robustness_line, robustness_reasons

    print(robustness_line(m))
    reasons = robustness_reasons(m, s.robustness)
    if not s.robustness.any:
        print("(no [robustness] limits on this scenario; docs/robust-loop.md)")
    elif reasons:
        for r in reasons:
            print(f"  - {r}")
    else:
        print("every [robustness] limit of the scenario holds")


def _x90_table(x90: dict[str, float], limits: dict[str, float]) -> None:
    from halfcar_tune.compute.augmented import UNITS, VARIABLES

    print(f"{'variable':<12}{'x90':>12}  {'unit':<7}{'limit':>10}{'ratio':>8}  ok")
    for v in VARIABLES:
        if v not in x90:
            continue
        lim = limits.get(v)
        ratio = f"{x90[v] / lim:8.3f}" if lim else " " * 8
        ok = ("yes" if x90[v] <= lim else "NO") if lim else ""
        lim_s = f"{lim:10.4g}" if lim else " " * 10
        print(f"{v:<12}{x90[v]:12.5g}  {UNITS[v]:<7}{lim_s}{ratio}  {ok}")


def _evaluate_lqg(args: argparse.Namespace, plant: Plant, weights: Any) -> int:
    """``evaluate`` of the sampled LQG controller of the scenario's ``[sensors]``: the x90 a
    search's trial of the same weights stores (the sampled loop at the sample instants)."""
    from halfcar_tune.compute.augmented import UNITS
    from halfcar_tune.study.problem.objectives import measure, sampled_plant

    s = plant.scenario
    assert s.sensors is not None
    m = measure(plant, args.method, weights, controller="lqg")
    sp = sampled_plant(plant)
    from halfcar_tune.compute.robustness import lqg_robustness
    from halfcar_tune.study.problem.objectives import lqg_controller

    robust = lqg_robustness(sp, lqg_controller(plant, args.method, weights, sp))
    limits = s.limits.as_dict()
    x90 = {k: float(v) for k, v in m.x90.items()}
    finite = {k: (v if math.isfinite(v) else None) for k, v in x90.items()}  # JSON: null
    if args.json:
        print(json.dumps({
            "scenario": s.name,
            "method": args.method,
            "controller": "lqg",
            "sensors": list(sp.meas.names),
            "sample_rate": s.sensors.sample_rate,
            "delay_samples": s.sensors.delay_samples,
            "weights": weights.as_dict(),
            "units": {k: UNITS[k] for k in x90 if k in UNITS},
            "x90": finite,
            "limits": limits,
            "ratios": {v: x90[v] / lim for v, lim in limits.items()},
            "spectral_abscissa": m.spectral_abscissa,
            **_robust_json(robust, s),
        }, indent=2, allow_nan=False))
        return 0
    print(f"scenario {s.name}, method {args.method}, road sigma {s.road.std * 1e3:.3g} mm, "
          f"Gd(n0) {s.road.gd_n0:.4g} m^3, V {s.road.speed:g} m/s")
    print(f"controller: the sampled LQG controller of the scenario's {len(sp.meas.names)} "
          f"sensors ({', '.join(sp.meas.names)}) at {s.sensors.sample_rate:g} Hz, delay "
          f"{s.sensors.delay_samples} samples (--controller state evaluates the continuous "
          "state feedback)")
    _x90_table(x90, limits)
    print(f"spectral abscissa {m.spectral_abscissa:.4g} 1/s (of the sampled loop: ln(spectral "
          "radius) / sample time)")
    _robust_text(robust, s)
    return 0



def _evaluate_conditions(args: argparse.Namespace, plant: Plant, weights: Any) -> int:
    """``evaluate`` on a scenario with operating conditions: the nominal design on every
    condition, one row per condition, the worst condition of each variable marked."""
    from halfcar_tune.compute.augmented import UNITS
    from halfcar_tune.compute.robust import evaluate_robust_design, prepare_robust
    from halfcar_tune.model.scenario import TABLE3_VARIABLES
    from halfcar_tune.model.vehicle import INPUTS, STATES
    from halfcar_tune.study.problem.objectives import OBJECTIVES, robust_measures

    s = plant.scenario
    assert s.conditions is not None
    rp = prepare_robust(plant)
    ev = evaluate_robust_design(rp, _design(plant, args.method, weights))
    m = robust_measures(rp, ev)
    limits = s.limits.as_dict()
    if args.json:
        conditions = {}
        for cond, p in zip(s.conditions, rp.plants, strict=True):
            cm = m.conditions[cond.name]
            conditions[cond.name] = {
                "overrides": {**{f"vehicle.{k}": v for k, v in cond.vehicle},
                              **{f"road.{k}": v for k, v in cond.road},
                              **({"gd_n0_scale": cond.gd_n0_scale}
                                 if cond.gd_n0_scale != 1.0 else {})},
                "road": {"speed": p.scenario.road.speed, "gd_n0": p.scenario.road.gd_n0},
                "x90": dict(cm.x90),
                "ratios": {v: cm.x90[v] / lim for v, lim in limits.items()},
                "objectives": {k: getattr(cm, k) for k in OBJECTIVES},
                "feasible": cm.feasible,
                "spectral_abscissa": cm.spectral_abscissa,
            }
        print(json.dumps({
            "scenario": s.name,
            "method": args.method,
            **_weights_json(args, weights),
            "nominal": rp.names[0],
            "units": dict(UNITS),
            "limits": limits,
            "conditions": conditions,
            "worst": {v: {"condition": m.worst_condition[v], "x90": m.x90[v],
                          **({"ratio": m.x90[v] / limits[v]} if v in limits else {})}
                      for v in m.x90},
            "objectives": {k: {"value": getattr(m, k), "condition": m.worst_condition[k]}
                           for k in OBJECTIVES},
            "feasible": m.feasible,
            "gain": {"rows": list(INPUTS), "columns": list(STATES),
                     "units": [_gain_unit(c) for c in STATES],
                     "values": ev.design.K.tolist()},
        }, indent=2))
        return 0
    width = max(12, *(len(n) + 1 for n in rp.names))
    print(f"scenario {s.name}, method {args.method}, designed on the nominal condition "
          f"{rp.names[0]}, evaluated on {len(rp)} conditions")
    print("x90 / limit of each Table 3 variable (above 1: the limit is exceeded); * marks the "
          "worst condition of each column")
    cols = [*TABLE3_VARIABLES, "handling"]
    print(f"{'condition':<{width}}{'V m/s':>6}{'m_p1':>6}" + "".join(f"{c:>9}" for c in cols)
          + "  ok")
    for name, p in zip(rp.names, rp.plants, strict=True):
        cm = m.conditions[name]
        cells = []
        for v in cols:
            value = cm.handling if v == "handling" else cm.x90[v] / limits[v]
            star = "*" if m.worst_condition[v] == name else " "
            cells.append(f"{value:8.3f}{star}")
        print(f"{name:<{width}}{p.scenario.road.speed:6g}{p.car.params.m_p1:6g}"
              + "".join(cells) + f"  {'yes' if cm.feasible else 'NO'}")
    worst = [m.handling if v == "handling" else m.x90[v] / limits[v] for v in cols]
    print(f"{'worst':<{width}}{'':12}" + "".join(f"{w:8.3f} " for w in worst)
          + f"  {'yes' if m.feasible else 'NO'}")
    print(f"worst case: comfort {m.comfort:.4g} ({m.worst_condition['comfort']}), handling "
          f"{m.handling:.4g} ({m.worst_condition['handling']}), force {m.force:.4g} "
          f"({m.worst_condition['force']}); spectral abscissa at most "
          f"{m.spectral_abscissa:.4g} 1/s")
    print("(handling = tyre-deflection x90 / the condition's static tyre deflection; "
          "--json gives every x90 in SI units)")
    return 0


def _gain_unit(state: str) -> str:
    """The unit of a gain entry on ``state``: force per unit of that state."""
    per = "rad" if state.startswith("theta") else "m"
    return f"N s/{per}" if state.endswith("_dot") else f"N/{per}"


def register(c: Commands) -> None:
    """Add ``evaluate``."""
    p = c.add("evaluate", "x90 of every response of one design, against the Table 3 limits")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH", help=c.scenario_help)
    p.add_argument("--method", default="adm", choices=["passive", "cm", "adm"],
                   help="passive (no actuator; ignores --weights), cm (states and forces "
                   "weighted) or adm (passenger accelerations weighted too) (default adm)")
    p.add_argument("--weights", metavar="NAME=VALUE,...", help=c.weights_help)
    p.add_argument("--weights-file", metavar="FILE", default=None,
                   help="a weights file (a gain design's weights/trial-<n>.json beside a "
                        "run's trials.csv, or a full Q, R, N weighting of your own: "
                        "docs/search.md) instead of --weights")
    p.add_argument("--controller", choices=["state", "lqg"], default=None,
                   help="state: the weights' continuous state-feedback gain; lqg: their "
                   "sampled LQG controller of the scenario's [sensors] (default lqg on a "
                   "scenario with [sensors], as run designs; the output names it)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (scenario, method, controller, weights, units, "
                   "x90, limits, "
                   "ratios, gain; on a scenario with [[conditions]]: conditions, each with its "
                   "overrides, road, x90, ratios and objectives, and worst) instead of the "
                   "table")
    p.set_defaults(func=_cmd_evaluate)
