"""The structure of the sampled LQG controller beyond its weights: what keeps it robust.

A plain LQG controller of the ride-height sensors, accelerometers and gyro is nominal-optimal
and fragile: its Kalman filter estimates the absolute heights the regulator feeds back from
what the sensors barely see (its slowest mode decays in 8 s), the loop's static gain on the
suspension travel all but cancels the springs (a passenger sinks the car by a metre), and a
0.3 % actuator gain error destabilises it (docs/robust.md). Three changes fix it at the
root; each is off unless a scenario's ``[lqg]`` table sets it::

    [lqg]
    recovery_force = 316.0   # N: the filter assumes an unknown force of this standard
                             # deviation per sample at each actuator (loop-transfer recovery)
    washout = 0.3            # Hz: the computed command is high-passed at this corner, so
                             # that no sensor has a static gain on the force ...
    travel_stiffness = 1e4   # N/m: ... but for this stiffness on each axle's travel

- **Loop-transfer recovery** (Doyle and Stein, 1979): fictitious process noise of variance
  ``recovery_force^2`` per sample on each actuator input, in the filter's model only. The
  filter then trusts the sensors over its model of the inputs, its estimate of the absolute
  heights follows them fast, and the loop broken at the actuator inputs approaches the
  regulator's own, with its margins. The loop is evaluated on the true noise.
- **Washout**: the command ``u`` the regulator computes from the estimate is applied as
  ``u - w``, ``w`` its first-order low-pass at ``washout``: zero static gain, so a static
  load, a sensor offset or a bias asks no steady force of the estimate's drift. The filter
  is fed the force actually applied.
- **Travel stiffness**: ``-travel_stiffness`` times each axle's travel sensor is added to
  that axle's command, a spring beside the suspension's: under a static load the car sinks
  ``k / (k + travel_stiffness)`` of the passive car's travel, and a ride-height-sensor offset
  asks ``travel_stiffness`` times the offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from halfcar_tune.errors import ParameterError
from halfcar_tune.model.hardware import parse_table

__all__ = ["LqgStructure", "parse_lqg_structure"]

_UNITS = {"recovery_force": "N", "washout": "Hz", "travel_stiffness": "N/m"}
_RANGES = {"recovery_force": (0.0, 1e6), "washout": (0.0, 10.0),
           "travel_stiffness": (0.0, 1e6)}
"""Accepted ranges [unit]: 1 MN of fictitious force, a 10 Hz washout (above the body's
modes, it would wash out the control itself) and 1 MN/m (15 x the front spring)."""


@dataclass(frozen=True, slots=True)
class LqgStructure:
    """Robustness structure of the sampled LQG controller (each None or 0: off). SI units."""

    recovery_force: float | None = None
    """Standard deviation of the fictitious force per sample at each actuator input in the
    filter's model [N] (loop-transfer recovery)."""
    washout: float | None = None
    """Corner of the first-order washout of the computed command [Hz]."""
    travel_stiffness: float | None = None
    """Stiffness added on each axle's travel sensor [N/m]."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(f"{f.name} must be a number {_UNITS[f.name]}, got "
                                     f"{value!r}")
            low, high = _RANGES[f.name]
            if not (math.isfinite(value) and low <= value <= high):
                raise ParameterError(f"{f.name} must be in [{low:g}, {high:g}] "
                                     f"{_UNITS[f.name]}, got {value!r}")

    @property
    def any(self) -> bool:
        """Whether any change from the plain LQG controller is set."""
        return any(getattr(self, f.name) for f in fields(self))

    def as_dict(self) -> dict[str, float | None]:
        """Every field by name (the study's identity records them)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def parse_lqg_structure(table: Any) -> LqgStructure:
    """The :class:`LqgStructure` of a scenario's ``[lqg]`` table (None: the plain LQG).

    Raises
    ------
    ParameterError
        An unknown key or a bad value, naming it (``lqg.washout must be ...``).
    """
    return LqgStructure() if table is None else parse_table(LqgStructure, table, "lqg")
