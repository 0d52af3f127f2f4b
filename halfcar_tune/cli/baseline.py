"""``baseline``: the paper's passive, CM and ADM designs beside Table 4, with plots."""

from __future__ import annotations

import argparse
from pathlib import Path

from halfcar_tune.cli._options import Commands, check_writable, scenario_arg, seed_number

__all__ = ["register"]


def _cmd_baseline(args: argparse.Namespace) -> int:
    from halfcar_tune.output.baseline_report import baseline_text, write_baseline
    from halfcar_tune.study.tables.baseline import run_baseline

    scenario = scenario_arg(args.scenario)
    from halfcar_tune.output.folders import REPORTS_DIR, safe_folder_name

    out = Path(args.out) if args.out else REPORTS_DIR / "baseline" / safe_folder_name(
        scenario.name)
    check_writable(out)
    result = run_baseline(scenario, seed=args.seed)
    print(baseline_text(result))
    for p in write_baseline(result, out):
        print(p)
    return 0


def register(c: Commands) -> None:
    """Add ``baseline``."""
    p = c.add("baseline", "the paper's passive, CM and ADM designs beside Table 4, with plots")
    p.add_argument("--scenario", default="paper", metavar="NAME|PATH", help=c.scenario_help)
    p.add_argument("--out", metavar="DIR",
                   help="output folder (default reports/baseline/<scenario>)")
    p.add_argument("--seed", type=seed_number, default=0, metavar="N",
                   help="seed of the road for the time histories, a whole number >= 0 "
                   "(default 0)")
    p.set_defaults(func=_cmd_baseline)
