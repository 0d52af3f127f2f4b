"""The hardware a linear design meets on the car: the actuator's force limit and lag, and the
suspension's end-stops (scenario blocks ``[actuator]`` and ``[stops]``).

Both are read by the time-domain verification (:mod:`halfcar_tune.compute.nonlinear`); the
linear covariance and the state-feedback designs do not depend on them (an LQG design and the
buildability limits read the actuator). A study's identity holds both, so that its verdicts
are never read for another car.

``[actuator]``
    ``max_force`` [N]: the largest force either actuator can exert (its command is clipped
    to ``+-max_force``); omitted, each actuator's limit is its ``[limits]`` force limit (500 N
    in the bundled scenarios). ``bandwidth`` [Hz], optional: a first-order force lag
    ``f' = 2 pi bandwidth (u - f)``, from 0.1 to 1000 Hz; omitted, the force follows its
    command at once. First order because the force loop of a hydraulic or electromechanical
    suspension actuator is dominated by one pole (the servo-valve/fluid compliance or the motor's
    current loop) over the 0-25 Hz band the body and the wheels respond in; see
    docs/verification.md.
``[stops]``
    ``travel1``, ``travel2`` [m]: the suspension travel (from the static ride height) beyond
    which the front and rear bump-stops engage, symmetric in bump and rebound;
    ``stiffness`` [N/m], optional: the stops' stiffness, by default ten times each
    suspension spring (``10 k1`` front, ``10 k2`` rear). A scenario without ``[stops]`` has no
    end-stops.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from halfcar_tune.errors import ParameterError

__all__ = ["MAX_BANDWIDTH", "MIN_BANDWIDTH", "STOP_STIFFNESS_FACTOR", "Actuator", "Stops",
           "parse_actuator", "parse_stops", "parse_table"]

STOP_STIFFNESS_FACTOR = 10.0
MIN_BANDWIDTH = 0.1
"""The slowest force lag accepted [Hz] (time constant 1.6 s): slower than the body's own
modes, no suspension actuator."""
MAX_BANDWIDTH = 1000.0
"""The fastest force lag accepted [Hz] (time constant 0.16 ms, a third of the simulation's
0.5 ms step and 40 times the 0-25 Hz band the car responds in): a faster lag cannot be told
from none (omit ``bandwidth`` for an ideal force source), and the simulation and the sampled
plant of a stiffer one grow without bound (1e12 Hz ran out of memory)."""
"""Default bump-stop stiffness as a multiple of the suspension spring it sits beside."""


def _check(where: str, name: str, value: Any, unit: str, *, optional: bool) -> None:
    if value is None and optional:
        return
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{where}.{name} must be a number in {unit}, got "
                             f"{type(value).__name__} {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise ParameterError(f"{where}.{name} must be positive and finite, got {value!r} {unit}")


@dataclass(frozen=True, slots=True)
class Actuator:
    """Force limit and lag of the two actuators, SI units.

    Parameters
    ----------
    max_force : float or None
        Largest force magnitude of either actuator [N]; None: each actuator's ``[limits]``
        force limit.
    bandwidth : float or None
        Corner frequency of the first-order force lag [Hz]; None: no lag.
    """

    max_force: float | None = None
    bandwidth: float | None = None

    def __post_init__(self) -> None:
        _check("actuator", "max_force", self.max_force, "N", optional=True)
        _check("actuator", "bandwidth", self.bandwidth, "Hz", optional=True)
        bw = self.bandwidth
        if bw is not None and not MIN_BANDWIDTH <= bw <= MAX_BANDWIDTH:
            raise ParameterError(f"actuator.bandwidth must be from {MIN_BANDWIDTH:g} to "
                                 f"{MAX_BANDWIDTH:g} Hz (a physical force lag; omit it for an "
                                 f"ideal force source), got {float(bw)!r} Hz")

    def force_limits(self, limit_f1: float, limit_f2: float) -> tuple[float, float]:
        """Force limit of each actuator [N]: ``max_force``, else the given limits."""
        if self.max_force is None:
            return float(limit_f1), float(limit_f2)
        return float(self.max_force), float(self.max_force)


@dataclass(frozen=True, slots=True)
class Stops:
    """Suspension end-stops: travel limits [m] and bump-stop stiffness [N/m].

    Parameters
    ----------
    travel1, travel2 : float
        Front and rear travel from the static ride height at which the stop engages [m]
        (the same in bump and rebound).
    stiffness : float or None
        Stiffness of every stop [N/m]; None: :data:`STOP_STIFFNESS_FACTOR` times the
        suspension spring beside it.
    """

    travel1: float = 0.08
    travel2: float = 0.08
    stiffness: float | None = None

    def __post_init__(self) -> None:
        _check("stops", "travel1", self.travel1, "m", optional=False)
        _check("stops", "travel2", self.travel2, "m", optional=False)
        _check("stops", "stiffness", self.stiffness, "N/m", optional=True)

    def stiffnesses(self, k1: float, k2: float) -> tuple[float, float]:
        """Stop stiffness front and rear [N/m] beside suspension springs ``k1, k2`` [N/m]."""
        if self.stiffness is None:
            return STOP_STIFFNESS_FACTOR * k1, STOP_STIFFNESS_FACTOR * k2
        return float(self.stiffness), float(self.stiffness)


def parse_table(cls: type, table: Any, where: str) -> Any:
    """``cls(**table)`` for a scenario's ``[where]`` table: a table that is not a mapping, or
    holds a key ``cls`` has no field of, is a one-line error naming it; a bad value's error
    from ``cls`` is prefixed with ``where.`` (unless it already names it)."""
    if not isinstance(table, Mapping):
        raise ParameterError(f"{where} must be a table (got {table!r})")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - names)
    if unknown:
        raise ParameterError(f"unknown key {where}.{unknown[0]} (known: "
                             f"{', '.join(sorted(names))})")
    try:
        return cls(**dict(table))
    except ParameterError as exc:
        msg = str(exc)
        raise ParameterError(msg if msg.startswith(f"{where}.") else f"{where}.{msg}") from None


def parse_actuator(table: Any) -> Actuator:
    """An :class:`Actuator` from a scenario's ``[actuator]`` table (unknown keys are errors)."""
    return parse_table(Actuator, table, "actuator")


def parse_stops(table: Any) -> Stops:
    """A :class:`Stops` from a scenario's ``[stops]`` table (unknown keys are errors)."""
    return parse_table(Stops, table, "stops")
