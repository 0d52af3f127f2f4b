"""The command line starts light: building the parser of every command imports none of the
heavy libraries; each command imports what it needs when it runs."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("cvxpy", "matplotlib", "numba", "optuna", "pandas")


def test_building_the_parser_imports_nothing_heavy() -> None:
    code = ("import sys; from halfcar_tune.cli.app import build_parser; "
            "build_parser().parse_args(['scenarios']); "
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       check=True)
    assert r.stdout.strip() == ""


def test_every_command_module_registers_its_parser() -> None:
    from halfcar_tune.cli.app import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert list(sub.choices) == [  # type: ignore[call-overload]
        "evaluate", "controller", "verify", "baseline", "run", "report", "dashboard",
        "crosscheck", "bound", "direct", "export", "scenarios"]
