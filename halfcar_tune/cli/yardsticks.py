"""The yardstick commands: ``crosscheck`` (H2 SDP against Riccati), ``bound`` (the LMI
bound) and ``direct`` (the directly optimised gain)."""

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
    from halfcar_tune.study.yardsticks.sensor_bounds import SensorBounds

__all__ = ["register_bound", "register_crosscheck", "register_direct"]


def _cmd_crosscheck(args: argparse.Namespace) -> int:
    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.model.scenario import Weights
    from halfcar_tune.study.yardsticks.crosscheck import crosscheck_designs, crosscheck_study

    if args.study_name and args.weights:
        raise ParameterError("give either --weights or --study-name, not both")
    left_out: list[int] = []
    if args.study_name:
        from halfcar_tune.study.store.opening import load_existing_study
        from halfcar_tune.study.yardsticks.crosscheck import gain_designs_left_out

        study = load_existing_study(args.study_name, args.storage)
        method, rows = crosscheck_study(study)
        left_out = gain_designs_left_out(study)
    else:
        plant = prepare(scenario_arg(args.scenario))
        method = args.method
        w = Weights.from_mapping(parse_weights(args.weights or ""), base=plant.scenario.weights)
        rows = crosscheck_designs(plant, method, {
            "given weights" if args.weights else f"Table 5 {method.upper()}": w})
    if args.json:
        print(json.dumps({"method": method, "designs": [r.as_json() for r in rows],
                          "gain_designs_left_out": left_out}, indent=2))
    else:
        skipped = (f" (the gain designs, whose weighting is matched to their gain, are not "
                   f"cross-checked: trial {', '.join(map(str, left_out))})" if left_out else "")
        print(f"H2 SDP (cvxpy, Clarabel) against the Riccati design, method {method}{skipped}")
        print(f"{'design':<16}{'status':<16}{'gain rel diff':>15}{'cost rel diff':>15}  result")
        for r in rows:
            diffs = (f"{r.gain_rel_diff:15.3e}{r.cost_rel_diff:15.3e}" if r.status == "optimal"
                     else f"{'-':>15}{'-':>15}")
            print(f"{r.name:<16}{r.status:<16}{diffs}  "
                  + ("pass" if r.passed else f"FAIL: {r.reason}"))
    bad = [r for r in rows if not r.passed]
    if bad:
        names = ", ".join(r.name for r in bad)
        sys.stderr.write(f"{PROG}: error: {len(bad)} of {len(rows)} designs failed the "
                         f"cross-check ({names})\n")
        return 2
    return 0


def _cmd_direct(args: argparse.Namespace) -> int:
    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.model.scenario import TABLE3_VARIABLES

    if args.from_study:
        from halfcar_tune.study.store.opening import load_existing_study, study_scenario
        from halfcar_tune.study.tables.results import (
            best_feasible_designs,
            best_feasible_weights,
            trials_frame,
        )

        study = load_existing_study(args.from_study, args.storage)
        plant = prepare(study_scenario(study))
        method = str(study.user_attrs.get("method", args.method))
        starts: list[Any] = (best_feasible_weights(trials_frame(study), 3)
                             if plant.scenario.conditions is not None
                             else best_feasible_designs(trials_frame(study), 3))
    else:
        plant = prepare(args.scenario)
        method = args.method
        starts = []
    conds = plant.scenario.conditions
    from halfcar_tune.study.yardsticks.yardstick import checked_direct

    checked = checked_direct(plant, starts, method=method, robust=conds is not None,
                             solve="always")
    r = checked.result
    assert r is not None
    if args.json:
        print(json.dumps({**r.to_dict(), "from_cache": checked.from_cache,
                          "notes": list(checked.notes)}, indent=2))
        return 0
    for line in checked.notes:
        print(line)
    if r.status != "feasible":
        print(f"no stable gain meeting every limit was found from {r.starts} starts "
              f"({r.evaluations} evaluations)")
        return 0
    where = "" if conds is None else f" on all {len(conds)} conditions (worst case)"
    source = " (the cache's entry)" if checked.from_cache else ""
    holds = ("every Table 3 limit and a stability margin on every condition"
             if conds is not None else "every limit the search holds")
    print(f"scenario {r.scenario}: the best 2 x 12 gain on the plant states found{source} "
          "reaches comfort "
          f"{r.comfort:.5g}{where} under {holds} (spectral abscissa "
          f"{r.spectral_abscissa:.3g} 1/s; {r.starts} starts, {r.evaluations} evaluations)")
    from halfcar_tune.compute.augmented import UNITS

    for k in TABLE3_VARIABLES:
        print(f"  {k:<8} x90 {r.x90[k]:.4g} {UNITS[k]}")
    return 0


def _cmd_bound(args: argparse.Namespace) -> int:
    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.study.yardsticks.yardstick import (
        bound_limits_note,
        check_cache,
        checked_bound,
        scenario_caps,
    )

    check_cache()
    plant = prepare(scenario_arg(args.scenario))
    if plant.scenario.conditions is not None:
        return _bound_conditions(args, plant)
    from halfcar_tune.study.yardsticks.sensor_bounds import sensor_bounds

    checked = checked_bound(plant, use_cache=not args.no_cache, compute_missing=True)
    b = checked.result
    assert b is not None
    capped = (checked_bound(plant, use_cache=not args.no_cache, compute_missing=True,
                            caps=True) if scenario_caps(plant.scenario) else None)
    sb = sensor_bounds(plant)
    if args.json:
        extra: dict[str, Any] = {"sensor_bounds": sb.to_dict()} if sb is not None else {}
        if capped is not None and capped.result is not None:
            extra["with_caps"] = {**capped.result.to_dict(), "notes": list(capped.notes),
                                  "caps": scenario_caps(plant.scenario)}
        print(json.dumps({**b.to_dict(), "notes": list(checked.notes), **extra}, indent=2))
        return 0
    for line in checked.notes:
        print(line)
    if not b.feasible:
        print(f"infeasible: no linear state feedback meets these limits ({b.status})")
        for k, v in b.relax.items():
            value = "value not computed" if math.isnan(v) else f"to {v:.4g}"
            print(f"  relaxing the {k} limit alone makes it feasible ({value})")
        return 0
    if checked.notes:  # read from the cache: reached, a bound only by the solve that wrote it
        print(f"scenario {b.scenario}: the cache says the best comfort any linear state "
              f"feedback of the augmented state can reach is {b.comfort:.5g} (x90 / "
              f"acceleration limit; status {b.status}, relative tolerance {b.tolerance:g}); "
              "that it is a bound is the SDP solve's word, not checked here (--no-cache "
              "solves it again)")
    else:
        print(f"scenario {b.scenario}: the best comfort any linear state feedback of the "
              f"augmented state can reach is {b.comfort:.5g} (x90 / acceleration limit; "
              f"status {b.status}, relative tolerance {b.tolerance:g}; solved now)")
    print(f"its gain, recomputed with the Lyapunov equation, reaches {b.achieved_comfort:.5g}"
          " and meets every limit (the bound holds the Table 3 limits alone):")
    from halfcar_tune.compute.augmented import UNITS

    for k, v in b.x90.items():
        print(f"  {k:<8} x90 {v:.4g} {UNITS.get(k, '')}".rstrip())
    if capped is not None:
        for line in capped.notes:
            print(line)
        c = capped.result
        if c is not None and c.feasible:
            print(f"with the x90 caps as well: {c.comfort:.5g} {bound_limits_note(plant.scenario)}"
                  f"; its gain reaches {c.achieved_comfort:.5g}")
        elif c is not None:
            print(f"with the x90 caps as well: infeasible ({c.status}) "
                  f"{bound_limits_note(plant.scenario)}")
    if sb is not None:
        _print_sensor_bounds(sb)
    return 0


def _print_sensor_bounds(sb: SensorBounds) -> None:
    """The sampled state-feedback and output-feedback bounds of a scenario with sensors."""
    for b, who in ((sb.state, "a controller reading the whole state exactly"),
                   (sb.sensors, f"any controller of its {len(sb.sensor_names)} sensors ("
                                f"{', '.join(sb.sensor_names)})")):
        print(f"sampled at {b.sample_rate:g} Hz with {b.delay_samples} sample(s) of delay, "
              f"{who} reaches at best {b.comfort:.5g} ({b.status}; the LQG controller at the "
              f"final multipliers reaches {b.achieved_comfort:.5g}"
              f"{'' if b.achieved_feasible else ' but misses a cap'})")


def _bound_conditions(args: argparse.Namespace, plant: Plant) -> int:
    """``bound`` on a scenario with operating conditions: every condition's bound, and the
    largest, a lower bound on the worst-case comfort over the set."""
    from halfcar_tune.compute.lmi import BOUND_TOLERANCE
    from halfcar_tune.study.yardsticks.yardstick import robust_bound

    rb = robust_bound(plant, use_cache=not args.no_cache)
    top = rb.largest
    if args.json:
        print(json.dumps({
            "scenario": plant.scenario.name,
            "tolerance": BOUND_TOLERANCE,
            "conditions": {b.condition: {"status": b.status, "feasible": b.feasible,
                                         "comfort": None if b.comfort != b.comfort
                                         else b.comfort, "relax": dict(b.relax)}
                           for b in rb.bounds},
            "largest": None if top is None else {"condition": top.condition,
                                                 "comfort": top.comfort},
            "infeasible": [b.condition for b in rb.infeasible],
        }, indent=2))
        return 0
    print(f"scenario {plant.scenario.name}: the least comfort any linear state feedback of "
          "the augmented state reaches on each condition (LMI bound, x90 / acceleration limit, "
          "every other Table 3 limit met)")
    for b in rb.bounds:
        value = f"{b.comfort:.5g}" if b.feasible else "infeasible"
        mark = "  <- largest" if top is not None and b.condition == top.condition else ""
        print(f"  {b.condition:<20}{value:>12}  ({b.status}){mark}")
    for b in rb.infeasible:
        relax = ", ".join(f"{k} (to {v:.4g})" if v is not None else k
                          for k, v in b.relax.items()) or "none alone"
        print(f"on {b.condition} no linear state feedback meets every limit; relaxing one of "
              f"these alone would change that: {relax}")
    if top is not None and not rb.infeasible:
        print(f"the worst-case comfort of any design over the {len(rb.bounds)} conditions is at "
              f"least {top.comfort:.5g} (the bound of {top.condition})")
    return 0


def register_crosscheck(c: Commands) -> None:
    """Add ``crosscheck``."""
    p = c.add("crosscheck", "the H2 SDP (cvxpy) against the Riccati design, for given weights "
                "or a study's Pareto designs")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH",
                   help=c.scenario_help + "; with --study-name, the study's own")
    p.add_argument("--method", default="adm", choices=["cm", "adm"],
                   help="cm or adm (default adm; with --study-name, the study's own)")
    p.add_argument("--weights", metavar="NAME=VALUE,...", help=c.weights_help)
    p.add_argument("--study-name", metavar="NAME",
                   help="check the Pareto designs of this study instead")
    p.add_argument("--storage", default=c.default_storage, metavar="URL", help=c.storage_help)
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the table")
    p.set_defaults(func=_cmd_crosscheck)


def register_bound(c: Commands) -> None:
    """Add ``bound``."""
    p = c.add("bound", "LMI bound on the best comfort any linear state feedback can reach "
                "(on a scenario with [[conditions]]: on each condition, the largest bounding "
                "the worst case)")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH", help=c.scenario_help)
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the text")
    p.add_argument("--no-cache", action="store_true",
                   help="recompute even if studies/bound-cache.json holds it")
    p.set_defaults(func=_cmd_bound)


def register_direct(c: Commands) -> None:
    """Add ``direct``."""
    p = c.add("direct", "the 2 x 12 gain optimised directly (plant states only)")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH", help=c.scenario_help)
    p.add_argument("--method", default="adm", choices=["cm", "adm"],
                   help="the design whose Table 5 gain is the first start (default adm)")
    p.add_argument("--from-study", metavar="NAME",
                   help="also start from this study's three best feasible designs")
    p.add_argument("--storage", default=c.default_storage, metavar="URL", help=c.storage_help)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_direct)
