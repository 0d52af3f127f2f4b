"""Operating conditions: the same car at other speeds, loads and roads.

A scenario may declare ``[[conditions]]`` tables. Each names a condition and overrides fields
of ``[vehicle]`` and ``[road]``::

    [[conditions]]
    name = "v30-loaded-rough"
    vehicle = { m_p1 = 175.0, m_p2 = 175.0 }   # kg
    road = { speed = 30.0 }                    # m/s
    gd_n0_scale = 2.0                          # twice the nominal's (calibrated) Gd(n0)

The scenario's own values are the nominal condition, always the first of the set (named
``nominal``, or the scenario's top-level ``nominal_name``). The scenario's
``[calibration]`` applies to the nominal condition only: every other condition inherits the
nominal's calibrated ``gd_n0`` unless it sets ``road.gd_n0`` itself (a speed change must not
be calibrated away), and ``gd_n0_scale`` multiplies whichever ``gd_n0`` the condition has.

This module holds the overrides only; a condition's plant is built after the nominal one is
calibrated (:mod:`halfcar_tune.compute.robust`).
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from halfcar_tune.errors import ParameterError
from halfcar_tune.model.road import RoadParams
from halfcar_tune.model.vehicle import VehicleParams

__all__ = ["NAME_PATTERN", "Condition", "ConditionSet", "parse_conditions"]

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,39}")
"""A condition name: a letter or digit, then up to 39 letters, digits or ``_ . + -`` (it
becomes part of constraint names ``<condition>:<variable>`` and CSV column names)."""

_CONDITION_KEYS = ("name", "description", "vehicle", "road", "gd_n0_scale")


@dataclass(frozen=True)
class Condition:
    """One operating condition: overrides of the nominal vehicle and road.

    Overrides are ``(field, value)`` pairs in SI units (the units of
    :class:`~halfcar_tune.model.vehicle.VehicleParams` and
    :class:`~halfcar_tune.model.road.RoadParams`).
    """

    name: str
    """Unique within its set (:data:`NAME_PATTERN`)."""
    vehicle: tuple[tuple[str, float], ...] = ()
    """Overridden vehicle fields [SI units of each field]."""
    road: tuple[tuple[str, float], ...] = ()
    """Overridden road fields [SI units of each field]; without ``gd_n0`` the condition
    inherits the nominal's calibrated ``gd_n0``."""
    gd_n0_scale: float = 1.0
    """Factor on the condition's ``gd_n0`` (inherited or overridden) [-], positive."""
    description: str = ""

    def __post_init__(self) -> None:
        where = f"conditions {self.name!r}"
        if not isinstance(self.name, str) or not NAME_PATTERN.fullmatch(self.name):
            raise ParameterError(
                f"conditions: name {self.name!r} must be 1 to 40 letters, digits or _ . + - "
                "(starting with a letter or digit)")
        scale = self.gd_n0_scale
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not (
                0.0 < scale < float("inf")):
            raise ParameterError(f"{where}: gd_n0_scale must be a positive finite number, got "
                                 f"{scale!r}")
        for group, cls in (("vehicle", VehicleParams), ("road", RoadParams)):
            known = {f.name for f in fields(cls)}
            for key, _ in getattr(self, group):
                if key not in known:
                    raise ParameterError(f"{where}: unknown key {group}.{key} (known: "
                                         f"{', '.join(sorted(known))})")

    @property
    def is_nominal_copy(self) -> bool:
        """True if it overrides nothing (the nominal model under another name)."""
        return not self.vehicle and not self.road and self.gd_n0_scale == 1.0

    def apply(self, vehicle: VehicleParams, road: RoadParams) -> tuple[VehicleParams,
                                                                        RoadParams]:
        """The condition's vehicle and road, given the nominal (calibrated) ones.

        Raises
        ------
        ParameterError
            An overridden value is invalid; the message names the condition and the field.
        """
        where = f"conditions {self.name!r}"
        try:
            v = replace(vehicle, **dict(self.vehicle))
        except ParameterError as exc:
            raise ParameterError(f"{where}: vehicle.{exc}") from None
        try:
            r = replace(road, **dict(self.road))
            if self.gd_n0_scale != 1.0:
                r = replace(r, gd_n0=r.gd_n0 * self.gd_n0_scale)
        except ParameterError as exc:
            raise ParameterError(f"{where}: road.{exc}") from None
        return v, r


@dataclass(frozen=True)
class ConditionSet:
    """The operating conditions of a robust scenario, the nominal one first."""

    conditions: tuple[Condition, ...]

    def __post_init__(self) -> None:
        if not self.conditions:
            raise ParameterError("conditions: a condition set holds at least the nominal one")
        if not self.conditions[0].is_nominal_copy:
            raise ParameterError(f"conditions: the first condition "
                                 f"{self.conditions[0].name!r} must be the nominal one (no "
                                 "overrides)")
        seen: set[str] = set()
        for c in self.conditions:
            if c.name in seen:
                raise ParameterError(f"conditions: duplicate name {c.name!r}")
            seen.add(c.name)

    @property
    def names(self) -> tuple[str, ...]:
        """Condition names, the nominal first."""
        return tuple(c.name for c in self.conditions)

    @property
    def nominal(self) -> Condition:
        return self.conditions[0]

    def __len__(self) -> int:
        return len(self.conditions)

    def __iter__(self) -> Iterator[Condition]:
        return iter(self.conditions)


def _overrides(cond: str, group: str, table: Any) -> tuple[tuple[str, float], ...]:
    if not isinstance(table, Mapping):
        raise ParameterError(f"conditions {cond!r}: {group} must be a table (got {table!r})")
    out = []
    for key, value in table.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f"conditions {cond!r}: {group}.{key} must be a number, got "
                                 f"{type(value).__name__} {value!r}")
        out.append((str(key), float(value)))
    return tuple(out)


def parse_conditions(items: Any, *, nominal_name: str, vehicle: VehicleParams,
                     road: RoadParams) -> ConditionSet | None:
    """The condition set of a scenario file's ``[[conditions]]`` array (None without one).

    Every condition is applied once to the scenario's (uncalibrated) vehicle and road, so
    that a bad value is an error when the file is read, not when a plant is built.

    Raises
    ------
    ParameterError
        A table is malformed, a key or value is invalid, or a name repeats; the message names
        the condition and the field.
    """
    if items is None:
        return None
    if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
        raise ParameterError("conditions must be an array of tables ([[conditions]])")
    out = [Condition(nominal_name, description="the scenario's own vehicle and road")]
    for k, table in enumerate(items):
        name = table.get("name")
        if not isinstance(name, str):
            raise ParameterError(f"conditions[{k}]: name must be a string, got {name!r}")
        unknown = sorted(set(table) - set(_CONDITION_KEYS))
        if unknown:
            raise ParameterError(f"conditions {name!r}: unknown key {unknown[0]} (known: "
                                 f"{', '.join(_CONDITION_KEYS)})")
        description = table.get("description", "")
        if not isinstance(description, str):
            raise ParameterError(f"conditions {name!r}: description must be a string")
        cond = Condition(name, vehicle=_overrides(name, "vehicle", table.get("vehicle", {})),
                         road=_overrides(name, "road", table.get("road", {})),
                         gd_n0_scale=table.get("gd_n0_scale", 1.0), description=description)
        cond.apply(vehicle, road)
        out.append(cond)
    return ConditionSet(tuple(out))
