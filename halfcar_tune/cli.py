"""Command-line interface: ``halfcar-tune COMMAND [options]``, a thin layer over the API.

Every user error (bad option, bad scenario, weights for which no design exists) is printed
on one line and exits with status 2; nothing here imports cvxpy or matplotlib unless the
command needs it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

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
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ParameterError(f"--weights: {name.strip()} is not a number: {value!r}") from None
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
    out = Path(args.out) if args.out else Path("reports") / "baseline" / scenario.name
    _check_writable(out)
    result = run_baseline(scenario, seed=args.seed)
    for p in write_baseline(result, out):
        print(p)
    return 0


def _check_writable(out: Path) -> None:
    """Raise ParameterError unless ``out`` is (or can be made) a writable folder."""
    import os

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"--out: cannot create {out}: {exc.strerror}") from None
    if not out.is_dir() or not os.access(out, os.W_OK):
        raise ParameterError(f"--out: {out} is not a writable folder")


# ----------------------------------------------------------------------------- parser
def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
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
    p.add_argument("--seed", type=int, default=0, help="seed of the road for the time histories")
    p.set_defaults(func=_cmd_baseline)

    for register in _EXTRA_COMMANDS:
        register(sub)
    return parser


_EXTRA_COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = []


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
