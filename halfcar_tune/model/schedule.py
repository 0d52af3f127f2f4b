"""The speed schedule of a sampled controller: the table of speeds it is designed at and
the rule that picks one.

A sampled LQG controller carries a model of the road (its filter's road spectrum and the
rear wheel's delay behind the front, ``wheelbase / speed``): a controller designed for one
speed is the wrong one at another. Run unscheduled, the design of ``paper-sensors`` that a
200-trial run offers (``tests/data/lqg_gain_design.json``) passes 11 of the 26 cars within
the tolerances (speed 15-25 m/s among them; worst 3.0 x a limit, at 15 m/s; 12 of 26 with
another seed). The car measures its speed, so it runs the controller of the table speed
nearest to it: designs at the nominal speed and at steps of :data:`SCHEDULE_STEP` from it.
Measured on the same 26 cars: designed at each car's exact speed, 26 pass (worst 0.823 x a
limit); at steps of 1 m/s, the same to three digits; at steps of 2.5 m/s 26 too, but a
marginal weight design (26 of 26 exactly and at 1 m/s) passes 22; at steps of 5 m/s, 21.
The verification, the operating conditions and the export use this one table, so that what
is verified is what is exported.
"""

from __future__ import annotations

import math

from halfcar_tune.errors import ParameterError

__all__ = ["SCHEDULE_STEP", "schedule_speeds", "scheduled_speed"]

SCHEDULE_STEP = 1.0
"""Spacing of the schedule's speeds [m/s]."""


def scheduled_speed(nominal: float, speed: float) -> float:
    """The table speed [m/s] a car at ``speed`` [m/s] runs the controller of: the nearest of
    ``nominal + k SCHEDULE_STEP`` (a tie to the faster), at least one step above 0."""
    return _at(nominal, _step(nominal, speed))


def _step(nominal: float, speed: float) -> int:
    """The whole number of steps from ``nominal`` to the table speed nearest ``speed``."""
    if not (math.isfinite(speed) and speed > 0):
        raise ParameterError(f"speed must be positive and finite, got {speed!r} m/s")
    # a tie (to rounding: 1e-9 of a step) goes to the faster
    k = math.floor((speed - nominal) / SCHEDULE_STEP + 0.5 + 1e-9)
    while nominal + k * SCHEDULE_STEP <= 0:
        k += 1
    return k


def _at(nominal: float, k: int) -> float:
    """The table speed ``k`` steps from ``nominal`` [m/s] (the nominal itself for 0)."""
    return nominal if k == 0 else nominal + k * SCHEDULE_STEP


def schedule_speeds(nominal: float, low: float, high: float) -> tuple[float, ...]:
    """Every table speed [m/s] that a car between ``low`` and ``high`` [m/s] runs, in order
    (the nominal among them where it lies in the range)."""
    return tuple(_at(nominal, k) for k in range(_step(nominal, low), _step(nominal, high) + 1))
