"""Command-line interface: ``halfcar-tune COMMAND [options]``, a thin layer over the API.

Every user error (bad option, bad scenario, weights for which no design exists) is printed
on one line and exits with status 2; nothing here imports cvxpy or matplotlib unless the
command needs it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from halfcar_tune.errors import HalfcarError, ParameterError

__all__ = ["main", "parse_weights"]

PROG = "halfcar-tune"


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit status 2."""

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


# ----------------------------------------------------------------------------- evaluate
def _cmd_evaluate(args: argparse.Namespace) -> int:
    from halfcar_tune.compute.augmented import UNITS, VARIABLES
    from halfcar_tune.compute.evaluate import evaluate_design, make_design, prepare
    from halfcar_tune.model.scenario import Weights

    plant = prepare(args.scenario)
    s = plant.scenario
    weights = Weights.from_mapping(parse_weights(args.weights or ""), base=s.weights)
    ev = evaluate_design(plant, make_design(plant, args.method, weights))
    limits = s.limits.as_dict()
    if args.json:
        print(json.dumps({
            "scenario": s.name,
            "method": args.method,
            "weights": weights.as_dict(),
            "x90": ev.x90,
            "limits": limits,
            "gain": ev.design.K.tolist(),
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


# ----------------------------------------------------------------------------- baseline
def _cmd_baseline(args: argparse.Namespace) -> int:
    from halfcar_tune.model.scenario import load_scenario
    from halfcar_tune.output.baseline_report import write_baseline
    from halfcar_tune.study.baseline import run_baseline

    scenario = load_scenario(args.scenario)
    from halfcar_tune.output.folders import REPORTS_DIR, safe_folder_name

    out = Path(args.out) if args.out else REPORTS_DIR / "baseline" / safe_folder_name(
        scenario.name)
    _check_writable(out)
    result = run_baseline(scenario, seed=args.seed)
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
    from halfcar_tune.model.scenario import load_scenario
    from halfcar_tune.output.folders import report_folder
    from halfcar_tune.study.config import SearchConfig, default_study_name
    from halfcar_tune.study.opening import open_or_create_study
    from halfcar_tune.study.storage import parse_storage

    # validate everything before the study is touched
    scenario = load_scenario(args.scenario)
    parse_storage(args.storage)
    name = args.study_name or default_study_name(scenario.name, args.method, args.mode,
                                                 args.comfort)
    config = SearchConfig(scenario=scenario, method=args.method, mode=args.mode,
                          comfort=args.comfort, study_name=name, storage=args.storage,
                          seed=args.seed, jobs=args.jobs, sampler=args.sampler,
                          timeout=args.timeout, trials=args.trials)
    out = report_folder(name, args.out)
    _check_writable(out)
    open_or_create_study(config)  # the storage answers and the study matches, or an error
    print(f"study {name} in {args.storage}: {args.trials} complete trials, scenario "
          f"{scenario.name}, method {args.method}, mode {args.mode}, sampler {args.sampler}, "
          f"seed {args.seed}, jobs {args.jobs}", flush=True)
    return _run_and_report(args, scenario, name, out)


def _run_and_report(args: argparse.Namespace, scenario: Any, name: str, out: Path) -> int:
    from tqdm import tqdm

    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.output.study_tables import summary_frame, summary_text, write_study_csvs
    from halfcar_tune.study.search import Progress, tune

    bar = tqdm(total=args.trials, unit="trial", dynamic_ncols=True, mininterval=0.2,
               disable=True if args.quiet else None, file=sys.stdout)

    def progress(p: Progress) -> None:
        bar.n = p.complete
        bar.set_postfix_str(f"feasible {p.feasible}, best comfort {p.best_comfort:.4g}"
                            if p.feasible else "no feasible trial yet", refresh=False)
        bar.refresh()

    from halfcar_tune.study.yardstick import cached_bound, start_bound

    bound_proc = start_bound(scenario) if args.comfort == "raw" else None
    try:
        result = tune(args.trials, scenario, method=args.method, mode=args.mode,
                      comfort=args.comfort, study_name=name, storage=args.storage,
                      seed=args.seed, jobs=args.jobs, sampler=args.sampler,
                      timeout=args.timeout, progress=progress)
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
    if bound_proc is not None:
        try:
            bound_proc.wait(timeout=300)
        except subprocess.TimeoutExpired:
            bound_proc.kill()
    bound = cached_bound(plant) if args.comfort == "raw" else None
    feas = trials[trials["feasible"]]
    if bound and bound["feasible"] and not feas.empty:
        best = float(feas["comfort"].min())
        print(f"best feasible comfort {best:.4g} is {best / bound['comfort']:.3f} x the LMI "
              f"bound {bound['comfort']:.4g} (any linear feedback, road states included)")
    elif bound and not bound["feasible"]:
        print("LMI bound: no linear state feedback meets every limit of this scenario")
    n_complete = int((trials["state"] == "COMPLETE").sum())
    n_feasible = int(trials["feasible"].sum())
    n_fail = int((trials["state"] == "FAIL").sum())
    print(f"{n_complete} complete ({n_feasible} feasible), {n_fail} failed")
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


# ----------------------------------------------------------------------------- export
def _cmd_export(args: argparse.Namespace) -> int:
    from halfcar_tune.output.folders import report_folder
    from halfcar_tune.output.study_tables import write_study_csvs
    from halfcar_tune.study.opening import load_existing_study
    from halfcar_tune.study.storage import parse_storage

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
    from halfcar_tune.study.opening import load_existing_study
    from halfcar_tune.study.storage import parse_storage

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
    from halfcar_tune.study.storage import parse_storage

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
    from halfcar_tune.study.yardstick import crosscheck_designs, crosscheck_study

    if args.study_name and args.weights:
        raise ParameterError("give either --weights or --study-name, not both")
    if args.study_name:
        from halfcar_tune.study.opening import load_existing_study

        method, rows = crosscheck_study(load_existing_study(args.study_name, args.storage))
    else:
        plant = prepare(args.scenario)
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


def _cmd_bound(args: argparse.Namespace) -> int:
    from halfcar_tune.compute.evaluate import prepare
    from halfcar_tune.study.yardstick import bound_json

    plant = prepare(args.scenario)
    out = bound_json(plant, use_cache=not args.no_cache)
    if args.json:
        print(json.dumps({k: out[k] for k in ("scenario", "status", "feasible", "comfort",
                                              "x90", "achieved_comfort", "tolerance",
                                              "relax")}, indent=2))
        return 0
    if not out["feasible"]:
        print(f"infeasible: no linear state feedback meets these limits ({out['status']})")
        for k, v in out["relax"].items():
            value = "value not computed" if v is None else f"to {v:.4g}"
            print(f"  relaxing the {k} limit alone makes it feasible ({value})")
        return 0
    print(f"scenario {out['scenario']}: the best comfort any linear state feedback of the "
          f"augmented state can reach is {out['comfort']:.5g} (x90 / acceleration limit; "
          f"status {out['status']}, relative tolerance {out['tolerance']:g})")
    print(f"its gain, recomputed with the Lyapunov equation, reaches {out['achieved_comfort']:.5g}"
          " and meets every limit:")
    for k, v in out["x90"].items():
        print(f"  {k:<8} x90 {v:.4g}")
    return 0


# ----------------------------------------------------------------------------- parser
def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {v}")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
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
    parser = _Parser(prog=PROG, description="Automated LQR design search for a half-car "
                     "active suspension with passenger seats.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("evaluate", help="x90 of every response of one design")
    p.add_argument("--scenario", default="paper", help="name in studies/ or path (default paper)")
    p.add_argument("--method", default="adm", choices=["passive", "cm", "adm"])
    p.add_argument("--weights", help="Table 5 weights, e.g. x=1,theta=1,f2=8 (others: Table 5)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("baseline", help="the paper's passive, CM and ADM designs, with report")
    p.add_argument("--scenario", default="paper")
    p.add_argument("--out", help="output folder (default reports/baseline/<scenario>)")
    p.add_argument("--seed", type=_seed, default=0,
                   help="seed of the road for the time histories (default 0)")
    p.set_defaults(func=_cmd_baseline)

    from halfcar_tune.study.storage import DEFAULT_STORAGE

    p = sub.add_parser("run", help="search the weights (the main job)")
    p.add_argument("--trials", type=_positive_int, default=200,
                   help="complete trials the study ends with (default 200)")
    p.add_argument("--scenario", default="paper")
    p.add_argument("--method", default="adm", choices=["cm", "adm"])
    p.add_argument("--mode", default="pareto", choices=["pareto", "penalty"])
    p.add_argument("--comfort", default="raw", choices=["raw", "wk"],
                   help="passenger acceleration measure: raw or ISO 2631-1 Wk-weighted")
    p.add_argument("--study-name", help="default <scenario>-<method>-<mode>")
    p.add_argument("--storage", default=DEFAULT_STORAGE,
                   help=f"Optuna storage URL (default {DEFAULT_STORAGE})")
    p.add_argument("--seed", type=_seed, default=0,
                   help="seed of the samplers, a whole number >= 0 (default 0)")
    p.add_argument("--jobs", type=_positive_int, default=1, help="worker processes")
    p.add_argument("--sampler", default="auto", choices=["auto", "tpe", "nsga2", "random"],
                   help="auto: NSGA-II in pareto mode, TPE in penalty mode")
    p.add_argument("--timeout", type=float, help="stop starting trials after S seconds")
    p.add_argument("--out", help="output folder (default reports/<study>)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-report", action="store_true", help="do not write the report")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("report", help="write the report of a study (Markdown, HTML, plots)")
    p.add_argument("--study-name", required=True)
    p.add_argument("--storage", default=DEFAULT_STORAGE)
    p.add_argument("--out", help="output folder (default reports/<study>)")
    p.add_argument("--seed", type=_seed, default=0,
                   help="seed of the road for the time histories (default 0)")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("dashboard", help="live view of running studies (optuna-dashboard)")
    p.add_argument("--storage", default=DEFAULT_STORAGE)
    p.add_argument("--port", type=_port, default=8080,
                   help="TCP port on 127.0.0.1, 1 to 65535 (default 8080)")
    p.set_defaults(func=_cmd_dashboard)

    p = sub.add_parser("crosscheck", help="H2 SDP against the Riccati design (cvxpy)")
    p.add_argument("--scenario", default="paper")
    p.add_argument("--method", default="adm", choices=["cm", "adm"])
    p.add_argument("--weights", help="Table 5 weights, e.g. x=1,f2=8 (others: Table 5)")
    p.add_argument("--study-name", help="check the Pareto designs of this study")
    p.add_argument("--storage", default=DEFAULT_STORAGE)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_crosscheck)

    p = sub.add_parser("bound", help="LMI bound on the best comfort of any linear feedback")
    p.add_argument("--scenario", default="paper")
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-cache", action="store_true", help="recompute even if cached")
    p.set_defaults(func=_cmd_bound)

    p = sub.add_parser("export", help="write trials.csv and pareto.csv of a study")
    p.add_argument("--study-name", required=True)
    p.add_argument("--storage", default=DEFAULT_STORAGE)
    p.add_argument("--out", help="output folder (default reports/<study>)")
    p.set_defaults(func=_cmd_export)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except HalfcarError as exc:
        msg = " ".join(str(exc).split())
        sys.stderr.write(f"{PROG}: error: {msg}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"{PROG}: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
