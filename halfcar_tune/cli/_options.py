"""What the commands share: the parser class, argument types, helps, and the scenario
loader with its notices.

Every user error (bad option, bad scenario, weights for which no design exists) is printed
on one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TextIO

from halfcar_tune.errors import ParameterError

if TYPE_CHECKING:
    from halfcar_tune.compute.evaluate import Plant
    from halfcar_tune.model.scenario import Scenario

__all__ = ["PROG", "Commands", "Parser", "calibration_notice", "check_writable",
           "parse_weights", "scenario_arg"]

PROG = "halfcar-tune"


class HelpFormatter(argparse.HelpFormatter):
    """Help text wrapped at spaces only, so that names such as ``paper-table2`` stay whole."""

    def _split_lines(self, text: str, width: int) -> list[str]:
        import textwrap

        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        import textwrap

        return textwrap.fill(" ".join(text.split()), width, initial_indent=indent,
                             subsequent_indent=indent, break_on_hyphens=False)


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit status 2, and whose help wraps
    at spaces only."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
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


def scenario_arg(arg: str, *, notices: TextIO | None = None) -> Scenario:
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



def check_writable(out: Path) -> None:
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



def whole_number(least: int) -> Callable[[str], int]:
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


seed_number = whole_number(0)
positive_int = whole_number(1)


def positive_number(text: str) -> float:
    """An argparse type: a positive finite number (a time, a length or a speed)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be positive and finite, got {text}")
    return v


def port_number(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port number from 1 to 65535, got {v}")
    return v



@dataclass(frozen=True)
class Commands:
    """The sub-command parsers of ``halfcar-tune`` and the helps their options share; each
    command module's ``register`` adds its parser(s) with :meth:`add`."""

    subparsers: argparse._SubParsersAction[Parser]
    scenario_help: str
    weights_help: str
    storage_help: str
    default_storage: str
    weight_names: str
    study_help: str = "name of a study in the storage"
    out_help: str = "output folder (default reports/<study name>)"

    def add(self, name: str, text: str) -> argparse.ArgumentParser:
        """A new sub-command ``name``; ``text`` is its one-line help and its description."""
        return self.subparsers.add_parser(name, help=text, description=text + ".")

    @classmethod
    def of(cls, subparsers: argparse._SubParsersAction[Parser]) -> Commands:
        """The shared helps, filled in from the scenarios and the storage's default."""
        from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights, list_scenarios
        from halfcar_tune.study.store.storage import DEFAULT_STORAGE

        table5 = ",".join(f"{n}={v:g}" for n, v in Weights().as_dict().items())
        weight_names = ", ".join(TABLE3_VARIABLES)
        return cls(
            subparsers=subparsers,
            scenario_help=(f"a bundled scenario ({', '.join(list_scenarios())}; see `{PROG} "
                           "scenarios`), else studies/NAME.toml of the working directory, or a "
                           "path to a .toml file (default paper)"),
            weights_help=(f"weights as name=value,...; names {weight_names}; names not given "
                          f"keep the scenario's (Table 5: {table5})"),
            storage_help=(f"Optuna storage URL: sqlite:///FILE.db, journal:FILE.journal or "
                          f"postgresql://HOST/DB (default {DEFAULT_STORAGE})"),
            default_storage=DEFAULT_STORAGE,
            weight_names=weight_names,
        )
