"""Validation shared by the parameter dataclasses of the model layer.

Each field carries its unit and its admissible range in ``dataclasses.field(metadata=...)``;
:func:`validate` checks an instance against them and :func:`from_mapping` builds one from a
scenario-file table, rejecting unknown keys. Every error names the field.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, Literal, TypeVar

from halfcar_tune.errors import ParameterError

Kind = Literal["positive", "nonnegative", "any"]
T = TypeVar("T")

__all__ = ["Kind", "from_mapping", "param", "validate"]


def param(default: float, *, unit: str, kind: Kind = "positive", doc: str = "") -> Any:
    """A dataclass field holding a real scalar with a unit and a range.

    Parameters
    ----------
    default : float
        Default value, in ``unit``.
    unit : str
        SI unit, for messages and docs.
    kind : {"positive", "nonnegative", "any"}
        Admissible range (always finite).
    doc : str
        One-line description.
    """
    return dataclasses.field(default=default, metadata={"unit": unit, "kind": kind, "doc": doc})


def validate(obj: object, *, where: str = "") -> None:
    """Check every float field of a parameter dataclass; raise :class:`ParameterError`.

    Parameters
    ----------
    obj : dataclass instance
        The parameters to check.
    where : str
        Prefix naming the table the values came from (for instance ``"vehicle"``).
    """
    prefix = f"{where}." if where else ""
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        if "kind" not in f.metadata:
            continue
        value = getattr(obj, f.name)
        name = f"{prefix}{f.name}"
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(
                f"{name} must be a number in {f.metadata['unit']}, got {type(value).__name__} "
                f"{value!r}"
            )
        if not math.isfinite(value):
            raise ParameterError(f"{name} must be finite, got {value!r}")
        kind = f.metadata["kind"]
        unit = "" if f.metadata["unit"] == "-" else f" {f.metadata['unit']}"  # "-": no unit
        if kind == "positive" and value <= 0:
            raise ParameterError(f"{name} must be positive, got {value!r}{unit}")
        if kind == "nonnegative" and value < 0:
            raise ParameterError(f"{name} must be non-negative, got {value!r}{unit}")


def from_mapping(cls: type[T], table: Mapping[str, Any], *, where: str, base: T | None = None) -> T:
    """Build a parameter dataclass from a scenario-file table.

    Parameters
    ----------
    cls : type
        The dataclass.
    table : mapping
        Keys are field names; unknown keys raise :class:`ParameterError`.
    where : str
        Name of the table, used in messages.
    base : instance of ``cls``, optional
        Values for the keys ``table`` does not set (the class defaults if omitted).
    """
    if not isinstance(table, Mapping):
        raise ParameterError(f"{where} must be a table (got {table!r})")
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(table) - names)
    if unknown:
        raise ParameterError(
            f"unknown key {where}.{unknown[0]} (known: {', '.join(sorted(names))})"
        )
    values = dict(table)
    try:
        if base is None:
            return cls(**values)
        return dataclasses.replace(base, **values)  # type: ignore[type-var]
    except ParameterError as exc:
        raise ParameterError(f"{where}.{exc}") from None
