"""Command-line interface: ``halfcar-tune COMMAND [options]``, a thin layer over the API.

Every user error (bad option, bad scenario, weights for which no design exists) is printed
on one line and exits with status 2; nothing here imports cvxpy or matplotlib unless the
command needs it.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TextIO

from halfcar_tune.errors import HalfcarError, ParameterError

if TYPE_CHECKING:
    import optuna

    from halfcar_tune.compute.evaluate import Plant
    from halfcar_tune.model.scenario import Scenario
    from halfcar_tune.study.engine.config import SearchConfig
    from halfcar_tune.study.store.storage import StorageSpec

__all__ = ["calibration_notice", "console", "main", "parse_weights"]

PROG = "halfcar-tune"


class _HelpFormatter(argparse.HelpFormatter):
    """Help text wrapped at spaces only, so that names such as ``paper-table2`` stay whole."""

    def _split_lines(self, text: str, width: int) -> list[str]:
        import textwrap

        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        import textwrap

        return textwrap.fill(" ".join(text.split()), width, initial_indent=indent,
                             subsequent_indent=indent, break_on_hyphens=False)


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit status 2, and whose help wraps
    at spaces only."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def parse_weights(text: str) -> dict[str, float]:
    """Parse ``x=1,theta=2.5,...`` into a mapping; raise ParameterError on bad input."""
    out: dict[str, float] = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep:
            raise ParameterError(f"--weights: expected name=value, got {item!r}")
        name = name.strip()
        if name in out:
            raise ParameterError(f"--weights: {name} given twice")
        try:
            out[name] = float(value)
        except ValueError:
            raise ParameterError(f"--weights: {name} is not a number: {value!r}") from None
    return out


def _scenario(arg: str, *, notices: TextIO | None = None) -> Scenario:
    """The scenario of ``--scenario``; a note on stderr if a bundled name hides the user's
    ``studies/NAME.toml``, and with ``notices`` the :func:`calibration_notice` written there
    (the first line of ``evaluate`` and ``run``)."""
    from halfcar_tune.model.scenario import load_scenario, shadowed_user_file

    hidden = shadowed_user_file(arg)
    if hidden is not None:
        sys.stderr.write(f"{PROG}: note: {arg!r} is the bundled scenario; {hidden} is not read "
                         f"(give --scenario {hidden} for it)\n")
    scenario = load_scenario(arg)
    if notices is not None:
        from halfcar_tune.compute.evaluate import prepare

        plant = prepare(scenario)
        line = calibration_notice(plant)
        if line:
            print(line, file=notices, flush=True)
        conds = scenario.conditions
        if conds is not None and len(conds) > 1:
            own = sum(1 for c in conds.conditions[1:] if any(k == "gd_n0" for k, _ in c.road))
            print(f"conditions: {len(conds)} (the scenario itself, named {conds.names[0]!r}, "
                  "first); "
                  f"{len(conds) - 1 - own} of the {len(conds) - 1} others set no road.gd_n0 "
                  f"and inherit the nominal's Gd(n0) {plant.scenario.road.gd_n0:.4g} m^3 "
                  "(times their gd_n0_scale)", file=notices, flush=True)
    return scenario


def calibration_notice(plant: Plant) -> str | None:
    """One line saying what the scenario's ``[calibration]`` rescaled (the road's ``Gd(n0)``
    before and after, and the passive x90 it aims at), or None if it has no calibration."""
    from halfcar_tune.compute.augmented import UNITS

    r = plant.rescaling
    if r is None:
        return None
    from halfcar_tune.model.scenario import CALIBRATION_REFERENCES

    unit = UNITS[r.variable]
    on = ""
    if r.differs or r.reference != "paper":
        on = f" on {CALIBRATION_REFERENCES[r.reference]}"
    tail = ""
    if r.differs:
        tail = ("; this scenario's car and speed are evaluated on that road "
                '(calibration.reference = "scenario" calibrates on them instead)')
    return (f"calibration: road Gd(n0) rescaled from {r.gd_n0_before:.4g} to "
            f"{r.gd_n0_after:.4g} m^3 so that the passive x90 of {r.variable}{on} is "
            f"{r.target:g} {unit} (it was {r.passive_x90:.4g} {unit}){tail}")


# ----------------------------------------------------------------------------- evaluate
def _cmd_evaluate(args: argparse.Namespace) -> int:
    from halfcar_tune.compute.augmented import UNITS, VARIABLES
    from halfcar_tune.compute.evaluate import evaluate_design, make_design, prepare
    from halfcar_tune.model.scenario import Weights
    from halfcar_tune.model.vehicle import INPUTS, STATES

    plant = prepare(_scenario(args.scenario, notices=sys.stderr if args.json else sys.stdout))
    s = plant.scenario
    weights = Weights.from_mapping(parse_weights(args.weights or ""), base=s.weights)
    if args.method == "passive" and args.weights:
        sys.stderr.write(f"{PROG}: warning: --method passive has no controller and ignores "
                         "--weights\n")
    if s.conditions is not None:
        return _evaluate_conditions(args, plant, weights)
    ev = evaluate_design(plant, make_design(plant, args.method, weights))
    limits = s.limits.as_dict()
    if args.json:
        print(json.dumps({
            "scenario": s.name,
            "method": args.method,
            "weights": weights.as_dict(),
            "units": dict(UNITS),
            "x90": ev.x90,
            "limits": limits,
            "ratios": {v: ev.x90[v] / lim for v, lim in limits.items()},
            "gain": {"rows": list(INPUTS), "columns": list(STATES),
                     "units": [_gain_unit(c) for c in STATES],
                     "values": ev.design.K.tolist()},
        }, indent=2))
        return 0
    print(f"scenario {s.name}, method {args.method}, road sigma {s.road.std * 1e3:.3g} mm, "
          f"Gd(n0) {s.road.gd_n0:.4g} m^3, V {s.road.speed:g} m/s")
    print(f"{'variable':<12}{'x90':>12}  {'unit':<7}{'limit':>10}{'ratio':>8}  ok")
    for v in VARIABLES:
        lim = limits.get(v)
        ratio = f"{ev.x90[v] / lim:8.3f}" if lim else " " * 8
        ok = ("yes" if ev.x90[v] <= lim else "NO") if lim else ""
        lim_s = f"{lim:10.4g}" if lim else " " * 10
        print(f"{v:<12}{ev.x90[v]:12.5g}  {UNITS[v]:<7}{lim_s}{ratio}  {ok}")
    print(f"spectral abscissa {ev.spectral_abscissa:.4g} 1/s")
    return 0


def _cmd_controller(args: argparse.Namespace) -> int:
    """``controller``: the sampled LQG controller of one design, exported."""
    from halfcar_tune.compute.evaluate import evaluate_design, make_design, prepare
    from halfcar_tune.compute.lqg import check_sample_rate, evaluate_lqg, lqg_design
    from halfcar_tune.compute.sampled import sample_plant
    from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
    from halfcar_tune.output.controller import write_controller

    method = args.method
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
        scenario = study_scenario(study)
        if args.scenario is not None:
            scenario = _scenario(args.scenario)
        weights = row_weights(rows.iloc[0])
        method = str(study.user_attrs.get("method", method))
    else:
        if args.trial is not None:
            raise ParameterError("--trial needs --study-name")
        scenario = _scenario(args.scenario or "paper-sensors")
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
    sp = sample_plant(plant, s.sensors, actuator_bandwidth=None)
    ctrl = lqg_design(sp, d)
    ev = evaluate_lqg(sp, ctrl)
    js, h = write_controller(Path(args.out), ctrl, scenario=s.name,
                             weights=weights.as_dict(), x90=ev.x90)
    print(f"scenario {s.name}, method {method}: LQG on {len(ctrl.inputs)} sensors "
          f"({', '.join(ctrl.inputs)}) at {s.sensors.sample_rate:g} Hz, delay "
          f"{s.sensors.delay_samples} samples, {ctrl.A.shape[0]} controller states, "
          f"spectral radius {ev.spectral_radius:.6f}")
    print(f"{'variable':<10}{'LQG/limit':>11}{'state/limit':>13}{'cost':>8}")
    limits = s.limits.as_dict()
    for v in TABLE3_VARIABLES:
        print(f"{v:<10}{ev.x90[v] / limits[v]:11.3f}{sf[v] / limits[v]:13.3f}"
              f"{ev.x90[v] / sf[v]:8.3f}")
    print(f"wrote {js} and {h}")
    return 0


def _evaluate_conditions(args: argparse.Namespace, plant: Plant, weights: Any) -> int:
    """``evaluate`` on a scenario with operating conditions: the nominal design on every
    condition, one row per condition, the worst condition of each variable marked."""
    from halfcar_tune.compute.augmented import UNITS
    from halfcar_tune.compute.evaluate import make_design
    from halfcar_tune.compute.robust import evaluate_robust_design, prepare_robust
    from halfcar_tune.model.scenario import TABLE3_VARIABLES
    from halfcar_tune.model.vehicle import INPUTS, STATES
    from halfcar_tune.study.engine.objectives import OBJECTIVES, robust_measures

    s = plant.scenario
    assert s.conditions is not None
    rp = prepare_robust(plant)
    ev = evaluate_robust_design(rp, make_design(plant, args.method, weights))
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
            "weights": weights.as_dict(),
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


# ----------------------------------------------------------------------------- baseline
def _cmd_baseline(args: argparse.Namespace) -> int:
    from halfcar_tune.output.baseline_report import baseline_text, write_baseline
    from halfcar_tune.study.tables.baseline import run_baseline

    scenario = _scenario(args.scenario)
    from halfcar_tune.output.folders import REPORTS_DIR, safe_folder_name

    out = Path(args.out) if args.out else REPORTS_DIR / "baseline" / safe_folder_name(
        scenario.name)
    _check_writable(out)
    result = run_baseline(scenario, seed=args.seed)
    print(baseline_text(result))
    for p in write_baseline(result, out):
        print(p)
    return 0


def _check_writable(out: Path) -> None:
    """Raise ParameterError unless ``out`` is (or can be made) a writable folder.

    Nothing is created: the folder is made by the first file written into it, so a command
    that fails before writing leaves no empty folder behind.
    """
    import os

    probe = out
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and (not probe.is_dir() or not os.access(probe, os.W_OK)):
        where = out if probe == out else f"{out} (its parent {probe})"
        raise ParameterError(f"--out: {where} is not a writable folder")


# ----------------------------------------------------------------------------- run
def _cmd_run(args: argparse.Namespace) -> int:
    from halfcar_tune.output.folders import report_folder
    from halfcar_tune.study.engine.config import (
        SearchConfig,
        default_study_name,
        resolve_controller,
    )
    from halfcar_tune.study.store.opening import open_or_create_study
    from halfcar_tune.study.store.storage import parse_storage

    # validate everything before the study is touched
    scenario = _scenario(args.scenario, notices=sys.stdout)
    parse_storage(args.storage)
    controller = resolve_controller(args.controller, scenario)
    name = args.study_name or default_study_name(scenario.name, args.method, args.mode,
                                                 args.comfort, controller)
    config = SearchConfig(scenario=scenario, method=args.method, mode=args.mode,
                          comfort=args.comfort, study_name=name, storage=args.storage,
                          seed=args.seed, jobs=args.jobs, sampler=args.sampler,
                          timeout=args.timeout, trials=args.trials, refine=args.refine,
                          verify=args.verify, controller=controller)
    out = report_folder(name, args.out)
    _check_writable(out)
    opened = open_or_create_study(config)  # the storage answers, the study matches, or an error
    print(f"study {name} in {args.storage}: {args.trials} complete trials, scenario "
          f"{scenario.name}, method {args.method}, mode {args.mode}, sampler {args.sampler}, "
          f"seed {args.seed}, jobs {args.jobs}, controller {controller}", flush=True)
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
    v = result.verification
    if v is None and config.controller_kind == "lqg" and args.verify:
        print("not verified in time domain: the nonlinear simulator takes state-feedback "
              "gains, not the sampled LQG controller (docs/sensors.md)")
    if v is not None:
        print(f"verified in time domain (saturation, tyre lift-off, end-stops, road events): "
              f"{v.verified} front designs this run, {v.passed} pass; the front of the designs "
              f"that pass has {v.front} (a design that fails is not feasible; trials.csv "
              "says why)")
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


# ----------------------------------------------------------------------------- export
def _cmd_export(args: argparse.Namespace) -> int:
    from halfcar_tune.output.folders import report_folder
    from halfcar_tune.output.study_tables import write_study_csvs
    from halfcar_tune.study.store.opening import load_existing_study
    from halfcar_tune.study.store.storage import parse_storage

    parse_storage(args.storage)
    out = report_folder(args.study_name, args.out)
    study = load_existing_study(args.study_name, args.storage)
    _check_writable(out)
    trials_csv, pareto_csv, _ = write_study_csvs(study, out)
    print(trials_csv)
    print(pareto_csv)
    return 0


# ----------------------------------------------------------------------------- report
def _cmd_report(args: argparse.Namespace) -> int:
    from halfcar_tune.output.folders import report_folder
    from halfcar_tune.study.store.opening import load_existing_study
    from halfcar_tune.study.store.storage import parse_storage

    parse_storage(args.storage)
    study = load_existing_study(args.study_name, args.storage)
    out = report_folder(args.study_name, args.out)
    from halfcar_tune.output.report import build_report, require_complete_trial

    require_complete_trial(study)  # before the folder is made
    _check_writable(out)
    for p in build_report(study, out, seed=args.seed):
        print(p)
    return 0


def _cmd_dashboard(args: argparse.Namespace) -> int:
    from halfcar_tune.study.store.storage import parse_storage

    spec = parse_storage(args.storage)
    try:
        import optuna_dashboard
    except ImportError:
        raise ParameterError(
            "optuna-dashboard is not installed: pip install optuna-dashboard "
            "(or pip install 'halfcar-tune[dashboard]')"
        ) from None
    _check_port_free(args.port)
    storage = spec.open()
    print(f"optuna-dashboard on http://127.0.0.1:{args.port}/ for {args.storage} (Ctrl-C stops)",
          flush=True)
    try:
        optuna_dashboard.run_server(storage, host="127.0.0.1", port=args.port)
    except OSError as exc:  # taken between the check and the server's own bind
        raise ParameterError(f"--port {args.port}: cannot listen on 127.0.0.1:{args.port}: "
                             f"{exc.strerror or exc}") from None
    return 0


def _check_port_free(port: int) -> None:
    """Raise ParameterError unless a server can listen on 127.0.0.1:``port``.

    The probe socket sets ``SO_REUSEADDR`` as the dashboard's server does, so connections
    of an earlier server still in TIME_WAIT do not count as "in use"; it is closed before
    the server starts.
    """
    import errno
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(("127.0.0.1", port))
            probe.listen(1)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise ParameterError(f"--port {port}: 127.0.0.1:{port} is in use") from None
            raise ParameterError(f"--port {port}: cannot listen on 127.0.0.1:{port}: "
                                 f"{exc.strerror or exc}") from None


# ----------------------------------------------------------------------------- yardstick
def _cmd_crosscheck(args: argparse.Namespace) -> int:
    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.model.scenario import Weights
    from halfcar_tune.study.yardsticks.yardstick import crosscheck_designs, crosscheck_study

    if args.study_name and args.weights:
        raise ParameterError("give either --weights or --study-name, not both")
    if args.study_name:
        from halfcar_tune.study.store.opening import load_existing_study

        method, rows = crosscheck_study(load_existing_study(args.study_name, args.storage))
    else:
        plant = prepare(_scenario(args.scenario))
        method = args.method
        w = Weights.from_mapping(parse_weights(args.weights or ""), base=plant.scenario.weights)
        rows = crosscheck_designs(plant, method, {
            "given weights" if args.weights else f"Table 5 {method.upper()}": w})
    if args.json:
        print(json.dumps({"method": method, "designs": [r.as_json() for r in rows]}, indent=2))
    else:
        print(f"H2 SDP (cvxpy, Clarabel) against the Riccati design, method {method}")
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
        from halfcar_tune.study.tables.results import best_feasible_weights, trials_frame

        study = load_existing_study(args.from_study, args.storage)
        plant = prepare(study_scenario(study))
        method = str(study.user_attrs.get("method", args.method))
        starts = best_feasible_weights(trials_frame(study), 3)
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
    print(f"scenario {r.scenario}: the best 2 x 12 gain on the plant states found{source} "
          "reaches comfort "
          f"{r.comfort:.5g}{where} (spectral abscissa {r.spectral_abscissa:.3g} 1/s; {r.starts} "
          f"starts, {r.evaluations} evaluations)")
    from halfcar_tune.compute.augmented import UNITS

    for k in TABLE3_VARIABLES:
        print(f"  {k:<8} x90 {r.x90[k]:.4g} {UNITS[k]}")
    return 0


def _cmd_bound(args: argparse.Namespace) -> int:
    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.study.yardsticks.yardstick import checked_bound

    plant = prepare(_scenario(args.scenario))
    if plant.scenario.conditions is not None:
        return _bound_conditions(args, plant)
    checked = checked_bound(plant, use_cache=not args.no_cache, compute_missing=True)
    b = checked.result
    assert b is not None
    if args.json:
        print(json.dumps({**b.to_dict(), "notes": list(checked.notes)}, indent=2))
        return 0
    for line in checked.notes:
        print(line)
    if not b.feasible:
        print(f"infeasible: no linear state feedback meets these limits ({b.status})")
        for k, v in b.relax.items():
            value = "value not computed" if math.isnan(v) else f"to {v:.4g}"
            print(f"  relaxing the {k} limit alone makes it feasible ({value})")
        return 0
    print(f"scenario {b.scenario}: the best comfort any linear state feedback of the "
          f"augmented state can reach is {b.comfort:.5g} (x90 / acceleration limit; "
          f"status {b.status}, relative tolerance {b.tolerance:g})")
    print(f"its gain, recomputed with the Lyapunov equation, reaches {b.achieved_comfort:.5g}"
          " and meets every limit:")
    from halfcar_tune.compute.augmented import UNITS

    for k, v in b.x90.items():
        print(f"  {k:<8} x90 {v:.4g} {UNITS.get(k, '')}".rstrip())
    return 0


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


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from halfcar_tune.model.scenario import USER_SCENARIOS_DIR, scenario_descriptions

    descriptions = scenario_descriptions()
    width = max(map(len, descriptions), default=0)
    for name, text in descriptions.items():
        print(f"{name:<{width}}  {text}")
    yours = sorted(p.stem for p in USER_SCENARIOS_DIR.glob("*.toml") if p.is_file())
    if yours:
        print(f"in {USER_SCENARIOS_DIR}/ (read by name unless bundled): {', '.join(yours)}")
    return 0


# ----------------------------------------------------------------------------- verify
VERIFY_FAILED_STATUS = 1
"""Exit status of ``verify`` when the design fails the verification (2 stays a user error)."""


def _verify_design_of(args: argparse.Namespace) -> tuple[Plant, Any, str]:
    """The plant, the gain and a label of the design ``verify`` was given."""
    from dataclasses import replace

    from halfcar_tune.compute.evaluate import make_design, prepare
    from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights

    if args.study_name is not None:
        if args.weights:
            raise ParameterError("give either --weights or --study-name with --trial, not both")
        if args.trial is None:
            raise ParameterError("--study-name needs --trial N (the trial number to verify)")
        from halfcar_tune.model.scenario import list_scenarios, load_scenario
        from halfcar_tune.study.store.opening import load_existing_study, study_scenario

        study = load_existing_study(args.study_name, args.storage)
        trials = [t for t in study.get_trials(deepcopy=False) if t.number == args.trial]
        if not trials or any(f"w_{n}" not in trials[0].params for n in TABLE3_VARIABLES):
            raise ParameterError(f"--trial: study {args.study_name!r} has no trial {args.trial} "
                                 "with weights")
        scenario = study_scenario(study)
        # a study stores no hardware: [actuator] and [stops] come from --scenario, else from
        # the bundled scenario of the study's name
        if args.scenario is not None:
            hw = load_scenario(args.scenario)
        elif scenario.name in list_scenarios():
            hw = load_scenario(scenario.name)
        else:
            hw = scenario
        plant = prepare(replace(scenario, actuator=hw.actuator, stops=hw.stops))
        weights = Weights(**{n: float(trials[0].params[f"w_{n}"]) for n in TABLE3_VARIABLES})
        method = str(study.user_attrs.get("method", args.method or "adm"))
        label = f"{args.study_name} trial {args.trial} ({method})"
    else:
        if args.trial is not None:
            raise ParameterError("--trial needs --study-name")
        plant = prepare(_scenario(args.scenario or "paper"))
        method = args.method or "adm"
        weights = Weights.from_mapping(parse_weights(args.weights or ""),
                                       base=plant.scenario.weights)
        label = f"{method} " + ("given weights" if args.weights else "scenario weights")
    if plant.scenario.conditions is not None:
        raise ParameterError("verify: a scenario with [[conditions]] is not supported yet; "
                             "verify the design on one condition's scenario")
    if method not in ("cm", "adm"):
        raise ParameterError(f"--method must be cm or adm, got {method!r}")
    return plant, make_design(plant, method, weights).K, label


def _cmd_verify(args: argparse.Namespace) -> int:
    import numpy as np

    from halfcar_tune.model.events import RoadEvent
    from halfcar_tune.study.verification.verify import DEFAULT_EVENTS, verify_design

    plant, K, label = _verify_design_of(args)
    events: tuple[RoadEvent, ...] = DEFAULT_EVENTS
    if args.event:
        events = tuple(RoadEvent(k, height=args.event_height, length=args.event_length,
                                 speed=args.event_speed) for k in args.event)
    if args.no_events:
        events = ()
    v = verify_design(plant, K, rng=np.random.default_rng(args.seed), label=label,
                      realisations=args.realisations, duration=args.duration, events=events)
    if args.json:
        print(json.dumps(v.to_dict(), indent=2))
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
              + (", LIMIT CYCLE" if e.limit_cycle else ""))
    if v.passes:
        print("passes: every Table 3 limit holds in simulation and every event settles")
        return 0
    print("FAILS:")
    for r in v.reasons:
        print(f"  - {r}")
    return VERIFY_FAILED_STATUS


# ----------------------------------------------------------------------------- parser
def _whole_number(least: int) -> Callable[[str], int]:
    """An argparse type: a whole number >= ``least``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if v < least:
            raise argparse.ArgumentTypeError(f"must be at least {least}, got {v}")
        return v

    return parse


_seed = _whole_number(0)
_positive_int = _whole_number(1)


def _positive_seconds(text: str) -> float:
    """An argparse type: a positive finite number (a time, a length or a speed)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be positive and finite, got {text}")
    return v


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port number from 1 to 65535, got {v}")
    return v


def _build_parser() -> argparse.ArgumentParser:
    from halfcar_tune import __version__
    from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights, list_scenarios
    from halfcar_tune.study.store.storage import DEFAULT_STORAGE

    table5 = ",".join(f"{n}={v:g}" for n, v in Weights().as_dict().items())
    weight_names = ", ".join(TABLE3_VARIABLES)
    scenario_help = (f"a bundled scenario ({', '.join(list_scenarios())}; see `{PROG} "
                     "scenarios`), else studies/NAME.toml of the working directory, or a path "
                     "to a .toml file (default paper)")
    weights_help = (f"weights as name=value,...; names {weight_names}; names not given keep "
                    f"the scenario's (Table 5: {table5})")
    storage_help = (f"Optuna storage URL: sqlite:///FILE.db, journal:FILE.journal or "
                    f"postgresql://HOST/DB (default {DEFAULT_STORAGE})")
    study_help = "name of a study in the storage"
    out_help = "output folder (default reports/<study name>)"

    parser = _Parser(prog=PROG, description="Automated LQR design search for a half-car "
                     "active suspension with passenger seats.")
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser,
                                metavar="COMMAND", help="one of the commands below")

    def command(name: str, text: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=text, description=text + ".")

    p = command("evaluate", "x90 of every response of one design, against the Table 3 limits")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH", help=scenario_help)
    p.add_argument("--method", default="adm", choices=["passive", "cm", "adm"],
                   help="passive (no actuator; ignores --weights), cm (states and forces "
                   "weighted) or adm (passenger accelerations weighted too) (default adm)")
    p.add_argument("--weights", metavar="NAME=VALUE,...", help=weights_help)
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (scenario, method, weights, units, x90, limits, "
                   "ratios, gain; on a scenario with [[conditions]]: conditions, each with its "
                   "overrides, road, x90, ratios and objectives, and worst) instead of the "
                   "table")
    p.set_defaults(func=_cmd_evaluate)

    p = command("controller", "the sampled LQG controller of one design (sensors, rate and "
                "delay from the scenario's [sensors]) as controller.json and controller.h")
    p.add_argument("--scenario", metavar="NAME|PATH",
                   help=scenario_help.replace("(default paper)", "(default paper-sensors; "
                                              "with --study-name, the study's own)"))
    p.add_argument("--method", default="adm", choices=["cm", "adm"],
                   help="cm or adm (default adm; with --study-name, the study's own)")
    p.add_argument("--weights", metavar="NAME=VALUE,...", help=weights_help)
    p.add_argument("--study-name", metavar="NAME", help="take the weights of a study's trial")
    p.add_argument("--trial", type=int, metavar="N", help="the trial's number (with "
                   "--study-name)")
    p.add_argument("--storage", default=DEFAULT_STORAGE, metavar="URL", help=storage_help)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_cmd_controller)

    p = command("verify", "time-domain check of one design on the car with its nonlinearities "
                "(actuator saturation and lag, tyre lift-off, end-stops) on random roads and road "
                "events; exit status 0 when it passes, 1 when it fails, 2 on bad input")
    p.add_argument("--scenario", metavar="NAME|PATH",
                   help=scenario_help + "; with --study-name the study's own model, with the "
                   "[actuator] and [stops] of this scenario (default: of the study's scenario "
                   "if bundled)")
    p.add_argument("--method", choices=["cm", "adm"],
                   help="the design (default adm; with --study-name, the study's own)")
    p.add_argument("--weights", metavar="NAME=VALUE,...", help=weights_help)
    p.add_argument("--study-name", metavar="NAME", help="verify a trial of this study")
    p.add_argument("--trial", type=_whole_number(0), metavar="N",
                   help="the trial number, with --study-name")
    p.add_argument("--storage", default=DEFAULT_STORAGE, metavar="URL", help=storage_help)
    p.add_argument("--seed", type=_seed, default=0, metavar="N",
                   help="seed of the road realisations, a whole number >= 0 (default 0)")
    p.add_argument("--realisations", type=_whole_number(2), default=12, metavar="N",
                   help="independent road realisations, at least 2 (default 12)")
    p.add_argument("--duration", type=_positive_seconds, default=600.0, metavar="S",
                   help="seconds of each realisation after a 10 s start-up (default 600: the "
                   "95 %% confidence half-width of every x90 below 2 %%)")
    p.add_argument("--event", action="append", choices=["bump", "pothole", "step", "ramp"],
                   help="a road event, repeatable (default: all four with their default sizes, "
                   "docs/verification.md)")
    p.add_argument("--event-height", type=_positive_seconds, metavar="M",
                   help="height (pothole: depth) of the --event ones [m] (default 0.05)")
    p.add_argument("--event-length", type=_positive_seconds, metavar="M",
                   help="length of the --event ones [m] (default: bump and pothole 0.5, step "
                   "0, ramp 2)")
    p.add_argument("--event-speed", type=_positive_seconds, metavar="M/S",
                   help="speed over the --event ones [m/s] (default: the scenario's)")
    p.add_argument("--no-events", action="store_true", help="the random road only")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (design, linear_x90, simulated_x90, ci, "
                   "saturated_fraction, lift_off_fraction, stop_hits, stop_fraction, seats, "
                   "events, passes, reasons, limits, max_force, settings, units)")
    p.set_defaults(func=_cmd_verify)

    p = command("baseline", "the paper's passive, CM and ADM designs beside Table 4, with plots")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH", help=scenario_help)
    p.add_argument("--out", metavar="DIR",
                   help="output folder (default reports/baseline/<scenario>)")
    p.add_argument("--seed", type=_seed, default=0, metavar="N",
                   help="seed of the road for the time histories, a whole number >= 0 "
                   "(default 0)")
    p.set_defaults(func=_cmd_baseline)

    p = command("run", f"search the ten weights ({weight_names}) of one method (the main job)")
    p.add_argument("--trials", type=_positive_int, default=200, metavar="N",
                   help="complete trials the study ends with; a rerun tops it up (default 200)")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH", help=scenario_help)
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
    p.add_argument("--storage", default=DEFAULT_STORAGE, metavar="URL", help=storage_help)
    p.add_argument("--seed", type=_seed, default=0, metavar="N",
                   help="seed of the samplers, a whole number >= 0 (default 0)")
    p.add_argument("--jobs", type=_positive_int, default=1, metavar="N",
                   help="worker processes (default 1)")
    p.add_argument("--sampler", default="auto", choices=["auto", "tpe", "nsga2", "qmc", "random"],
                   help="auto: NSGA-II in pareto mode, TPE in penalty mode; qmc: scrambled "
                        "Sobol points (default auto)")
    p.add_argument("--timeout", type=float, metavar="S",
                   help="stop starting trials after S seconds")
    p.add_argument("--refine", action=argparse.BooleanOptionalAction, default=True,
                   help="spend the last half of the trials (at most 100) on local SLSQP "
                        "refinement of the front (default: on)")
    p.add_argument("--out", metavar="DIR", help=out_help)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-report", action="store_true",
                   help="write the CSV files but not the report")
    p.add_argument("--verify", action=argparse.BooleanOptionalAction, default=True,
                   help="after the search, simulate the front's designs with the car's "
                        "nonlinearities and offer only those that pass (pareto mode, nominal "
                        "scenarios; default: on)")
    p.add_argument("--controller", choices=["state", "lqg"], default=None,
                   help="state: the weights' continuous state-feedback gain; lqg: their "
                        "sampled LQG controller on the scenario's [sensors] (default lqg on "
                        "a scenario with [sensors], else state)")
    p.set_defaults(func=_cmd_run)

    p = command("report", "write the report of a study (Markdown, HTML, CSV, plots)")
    p.add_argument("--study-name", required=True, metavar="NAME", help=study_help)
    p.add_argument("--storage", default=DEFAULT_STORAGE, metavar="URL", help=storage_help)
    p.add_argument("--out", metavar="DIR", help=out_help)
    p.add_argument("--seed", type=_seed, default=0, metavar="N",
                   help="seed of the road for the time histories, a whole number >= 0 "
                   "(default 0)")
    p.set_defaults(func=_cmd_report)

    p = command("dashboard", "live view of running studies (optuna-dashboard)")
    p.add_argument("--storage", default=DEFAULT_STORAGE, metavar="URL", help=storage_help)
    p.add_argument("--port", type=_port, default=8080, metavar="PORT",
                   help="TCP port on 127.0.0.1, 1 to 65535 (default 8080)")
    p.set_defaults(func=_cmd_dashboard)

    p = command("crosscheck", "the H2 SDP (cvxpy) against the Riccati design, for given weights "
                "or a study's Pareto designs")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH",
                   help=scenario_help + "; with --study-name, the study's own")
    p.add_argument("--method", default="adm", choices=["cm", "adm"],
                   help="cm or adm (default adm; with --study-name, the study's own)")
    p.add_argument("--weights", metavar="NAME=VALUE,...", help=weights_help)
    p.add_argument("--study-name", metavar="NAME",
                   help="check the Pareto designs of this study instead")
    p.add_argument("--storage", default=DEFAULT_STORAGE, metavar="URL", help=storage_help)
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the table")
    p.set_defaults(func=_cmd_crosscheck)

    p = command("bound", "LMI bound on the best comfort any linear state feedback can reach "
                "(on a scenario with [[conditions]]: on each condition, the largest bounding "
                "the worst case)")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH", help=scenario_help)
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the text")
    p.add_argument("--no-cache", action="store_true",
                   help="recompute even if studies/bound-cache.json holds it")
    p.set_defaults(func=_cmd_bound)

    p = command("direct", "the 2 x 12 gain optimised directly (plant states only)")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH", help=scenario_help)
    p.add_argument("--method", default="adm", choices=["cm", "adm"],
                   help="the design whose Table 5 gain is the first start (default adm)")
    p.add_argument("--from-study", metavar="NAME",
                   help="also start from this study's three best feasible designs")
    p.add_argument("--storage", default=DEFAULT_STORAGE, metavar="URL", help=storage_help)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_direct)

    p = command("export", "write trials.csv and pareto.csv of a study")
    p.add_argument("--study-name", required=True, metavar="NAME", help=study_help)
    p.add_argument("--storage", default=DEFAULT_STORAGE, metavar="URL", help=storage_help)
    p.add_argument("--out", metavar="DIR", help=out_help)
    p.set_defaults(func=_cmd_export)

    p = command("scenarios", "list the bundled scenarios with their descriptions")
    p.set_defaults(func=_cmd_scenarios)
    return parser


SIGPIPE_STATUS = 141
"""Exit status when the reader of standard output has gone (``halfcar-tune evaluate | head
-1``): 128 + SIGPIPE, what a shell reports for a tool the signal ends."""


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status.

    A closed standard output (the reader of a pipe exited) ends the command quietly with
    status :data:`SIGPIPE_STATUS`: standard output is pointed at ``os.devnull`` so that the
    interpreter's last flush does not fail again (the idiom of the Python documentation,
    "Note on SIGPIPE" in :mod:`signal`).
    """
    try:
        parser = _build_parser()
        args = parser.parse_args(argv)
        try:
            status = int(args.func(args))
        except HalfcarError as exc:
            msg = " ".join(str(exc).split())
            sys.stderr.write(f"{PROG}: error: {msg}\n")
            status = 2
        except KeyboardInterrupt:
            sys.stderr.write(f"{PROG}: interrupted\n")
            status = 130
        sys.stdout.flush()  # here, so that a closed pipe is met inside the handler below
        return status
    except BrokenPipeError:
        _detach_stdout()
        return SIGPIPE_STATUS


def _detach_stdout() -> None:
    """Point file descriptor 1 at ``os.devnull`` (the pipe's reader has gone)."""
    import os

    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # replaced by a non-file (tests' capture)
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


def console() -> NoReturn:
    """The ``halfcar-tune`` command: :func:`main`, then exit with its status.

    Before the interpreter exits, every object is moved to the collector's permanent
    generation (:func:`gc.freeze`): its final collections then skip the some 10^6 objects of
    Optuna, SQLAlchemy, pandas and scipy, which took 0.2 s of every command (a third of the
    start-up of ``run``), while the exit still runs every handler and closes every file.
    """
    import gc

    status = main()
    gc.freeze()
    raise SystemExit(status)


if __name__ == "__main__":
    console()
