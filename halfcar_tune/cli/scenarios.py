"""``scenarios``: the bundled scenarios with their descriptions."""

from __future__ import annotations

import argparse

from halfcar_tune.cli._options import Commands

__all__ = ["register"]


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


def register(c: Commands) -> None:
    """Add ``scenarios``."""
    p = c.add("scenarios", "list the bundled scenarios with their descriptions")
    p.set_defaults(func=_cmd_scenarios)
