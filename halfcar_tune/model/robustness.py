"""Robustness limits: what keeps a controller stable and level on a real car.

A design can meet every x90 limit on the nominal model and still be refused by the engineer
who puts it in a car: a loop that a 1 % actuator tolerance destabilises, a filter whose
height estimate drifts for tens of seconds, a controller that fights a passenger with kN of
steady force or answers a 1 mm ride-height-sensor offset with kN. A scenario's
``[robustness]`` table limits the measures of :mod:`halfcar_tune.compute.robustness`; each
limit is off unless set (docs/robust.md gives the values of the bundled scenarios and why)::

    [robustness]
    min_disk_margin = 0.67       # balanced multi-loop disk margin alpha at the actuator
                                 # inputs [-] (0.67: +-6.05 dB and +-37.0 deg at once)
    max_time_constant = 4.0      # slowest closed-loop mode, every mode included [s]
    load_travel_ratio = 1.0      # under a 75 kg passenger on either seat, each axle's
                                 # travel change within [0, this] x the passive car's [-]
    load_force = 450.0           # ... and the steady force it asks within this [N]
    offset_force = 100.0         # steady force from each sensor offset or bias [N]
    max_saturated_time_constant = 10.0   # slowest mode with each actuator delivering any
                                 # fraction 0-1 of its command (saturated) [s]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from halfcar_tune.errors import ParameterError
from halfcar_tune.model.hardware import parse_table

__all__ = ["RECOMMENDED", "Robustness", "parse_robustness", "relaxed_limits"]

_UNITS = {"min_disk_margin": "-", "max_time_constant": "s", "load_travel_ratio": "-",
          "load_force": "N", "offset_force": "N", "max_saturated_time_constant": "s"}


@dataclass(frozen=True, slots=True)
class Robustness:
    """Robustness limits (each None: off). SI units."""

    min_disk_margin: float | None = None
    """Least balanced multi-loop disk margin ``alpha`` at the actuator inputs [-], in (0, 2)."""
    max_time_constant: float | None = None
    """Largest time constant of any closed-loop mode, estimator included [s]."""
    load_travel_ratio: float | None = None
    """Under each seat's 75 kg passenger, each axle's steady travel change over the passive
    car's must lie in ``[0, load_travel_ratio]`` [-]."""
    load_force: float | None = None
    """Largest steady actuator force under each seat's passenger [N]."""
    offset_force: float | None = None
    """Largest steady actuator force from each sensor offset or bias [N]."""
    max_saturated_time_constant: float | None = None
    """Largest time constant of any closed-loop mode with each actuator delivering any
    fraction from 0 to 1 of its command, each channel and both (a saturated actuator's
    describing gain: a loop that some such pair destabilises can settle into a limit cycle
    against its stops of force) [s]."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            unit = "" if _UNITS[f.name] == "-" else f" {_UNITS[f.name]}"
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(f"{f.name} must be a number{unit}, got {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"{f.name} must be positive and finite, got {value!r}{unit}")
        if self.min_disk_margin is not None and not self.min_disk_margin < 2:
            raise ParameterError(f"min_disk_margin must be below 2 (a disk margin of 2 covers "
                                 f"every gain), got {self.min_disk_margin!r}")

    @property
    def any(self) -> bool:
        """Whether any limit is set."""
        return any(getattr(self, f.name) is not None for f in fields(self))

    def as_dict(self) -> dict[str, float | None]:
        """Every field by name (the study's identity records them)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @staticmethod
    def units() -> dict[str, str]:
        """The SI unit of every field."""
        return dict(_UNITS)


RECOMMENDED = Robustness(min_disk_margin=0.67, max_time_constant=4.0, load_travel_ratio=1.0,
                         load_force=450.0, offset_force=100.0,
                         max_saturated_time_constant=10.0)
"""The limits an engineer holds a production controller to (docs/robust-loop.md): +-6 dB and
+-37 deg at both actuator inputs at once; no mode slower than 4 s (the passive car's slowest
is 4.7 s); a passenger sinks each axle between 0 and 1 x the passive car's travel, asking at
most 450 N; each sensor offset or bias asks at most 100 N; with the actuators saturated
(each delivering any fraction 0-1 of its command) no mode slower than 10 s (the passive car,
both at 0, has 4.7 s). A scenario may relax them; a run says which it relaxes
(:func:`relaxed_limits`)."""

_LOWER = ("min_disk_margin",)
"""The limits that are lower bounds (a smaller value relaxes them)."""


def relaxed_limits(r: Robustness) -> tuple[str, ...]:
    """The fields of :data:`RECOMMENDED` that ``r`` leaves off or sets looser, in field
    order."""
    out = []
    for f in fields(Robustness):
        rec, got = getattr(RECOMMENDED, f.name), getattr(r, f.name)
        if got is None or (got < rec if f.name in _LOWER else got > rec):
            out.append(f.name)
    return tuple(out)


def parse_robustness(table: Any) -> Robustness:
    """The :class:`Robustness` of a scenario's ``[robustness]`` table (None: every limit off).

    Raises
    ------
    ParameterError
        An unknown key or a bad value, naming it (``robustness.min_disk_margin must be ...``).
    """
    return Robustness() if table is None else parse_table(Robustness, table, "robustness")
