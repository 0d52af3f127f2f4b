"""A trial's robustness: the measures of :mod:`halfcar_tune.compute.robustness` on the loop a
scenario's car runs, the constraints of its ``[robustness]`` limits, their Jacobians for the
local refinement, and the summary the tables show.

The state-feedback loop includes the scenario's ``[actuator] bandwidth`` lag where it declares
one (the search's x90 do not, the verification does); the sampled controller's loop is the one
:func:`~halfcar_tune.compute.robustness.lqg_robustness` builds (delay, lag, estimator).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.compute.robustness import (
    LIMITED_LOADS,
    RobustnessMeasures,
    lqg_robustness,
    robustness_constraints,
    slowest_gain_case,
    slowest_saturated_case,
    state_feedback_robustness,
)
from halfcar_tune.compute.sampled import SampledPlant

__all__ = [
    "FD_STEP",
    "ROBUST_COLUMNS",
    "lqg_robust_measures",
    "robust_summary",
    "state_robust_constraints",
    "state_robust_jacobian",
    "state_robust_measures",
]

Array = NDArray[np.float64]

ROBUST_COLUMNS: dict[str, tuple[str, str]] = {
    "disk_margin": ("-", "balanced multi-loop disk margin alpha at the actuator inputs"),
    "disk_gain_db": ("dB", "the simultaneous gain margin it guarantees, +-"),
    "disk_phase_deg": ("deg", "the simultaneous phase margin it guarantees, +-"),
    "time_constant": ("s", "slowest closed-loop time constant, every mode included"),
    "gain_range_stable": ("-", "1: stable at actuator gain 0.7 and 1.4, each and both"),
    "saturated_time_constant": ("s", "slowest time constant with the actuators saturated "
                                     "(each delivering 0-1 x its command; inf: unstable)"),
    "load_force": ("N", "largest steady actuator force under a 75 kg passenger on a seat"),
    "load_travel_ratio_min": ("-", "least travel change under a seat's passenger over the "
                                   "passive car's (an axle, a seat)"),
    "load_travel_ratio_max": ("-", "largest travel change under a seat's passenger over the "
                                   "passive car's"),
    "luggage_force": ("N", "largest steady actuator force under 100 kg over the rear axle"),
    "luggage_travel_rear": ("m", "rear travel change under 100 kg over the rear axle"),
    "offset_force": ("N", "largest steady actuator force from a sensor offset or bias "
                          "(1 mm ride height, 0.05 m/s^2, 0.5 deg/s)"),
}
"""The robustness columns of the trial tables: unit and meaning."""

FD_STEP = 1e-3
"""Forward-difference step of the robustness constraints' Jacobian [decades of a weight]."""
SCREEN = 0.25
"""When every robustness constraint is at least this far inside its limit (``<= -SCREEN``:
alpha at least 1.25 x its limit, the slowest mode at most 0.75 x, ...), its Jacobian rows are
given as zero instead of by differences: the refinement's SLSQP sees each constraint's exact
value at every point it tries, so it computes the rows again as soon as one comes near its
limit. On ``paper`` this is every design the refinement meets (alpha 0.97-1.47 against 0.67,
time constants below 0.9 s against 4 s), and it takes the refinement's cost back to what it
was without the limits (50 ms per step to 7 ms)."""


ROBUST_CONSTRAINT_KINDS = ("disk_margin", "time_constant", "gain_stability", "load_travel_low",
                           "load_travel_high", "load_force", "offset_force",
                           "saturated_stability")
"""The kinds of the robustness constraints (a name's part before its first ``:``;
:func:`~halfcar_tune.compute.robustness.robustness_constraints`)."""


def is_robust_constraint(name: str) -> bool:
    """Whether the constraint ``name`` is one of the ``[robustness]`` limits (its Jacobian
    rows come from forward differences, or are screened to zero: :data:`SCREEN`)."""
    return name.split(":")[0] in ROBUST_CONSTRAINT_KINDS


def state_robust_measures(plant: Plant, K: Array) -> RobustnessMeasures:
    """The measures of ``u = -K x`` on ``plant``'s car, through its actuator lag if any."""
    return state_feedback_robustness(plant.car, K,
                                     actuator_bandwidth=plant.scenario.actuator.bandwidth)


def lqg_robust_measures(sp: SampledPlant, ctrl: LqgController, *,
                        dips: Sequence[float] | None = None,
                        cases: Sequence[str] | None = None,
                        saturated: Sequence[str] | None = None) -> RobustnessMeasures:
    """The measures of the sampled controller ``ctrl`` on ``sp`` (``dips``: the disk margin
    at these frequencies [Hz] alone, ``cases`` these actuator-gain cases alone, ``saturated``
    these saturated cases alone, :func:`~halfcar_tune.compute.robustness.lqg_robustness`)."""
    return lqg_robustness(sp, ctrl, dips=dips, cases=cases, saturated=saturated)


def robust_summary(m: RobustnessMeasures) -> dict[str, float]:
    """The :data:`ROBUST_COLUMNS` of one design (NaN where a measure does not exist)."""
    limited = [r for r in m.static.loads if r.load.name in LIMITED_LOADS]
    ratios = np.array([r.ratio for r in limited]).ravel()
    ratios = ratios[np.isfinite(ratios)]
    luggage = [r for r in m.static.loads if r.load.name not in LIMITED_LOADS]
    return {
        "disk_margin": m.disk_margin.alpha,
        "disk_gain_db": m.disk_margin.gain_db,
        "disk_phase_deg": m.disk_margin.phase_deg,
        "time_constant": m.time_constant,
        "gain_range_stable": float(m.stable_gain_range),
        "saturated_time_constant": m.saturated_time_constant,
        "load_force": max((float(np.abs(r.force).max()) for r in limited), default=math.nan),
        "load_travel_ratio_min": float(ratios.min()) if ratios.size else math.nan,
        "load_travel_ratio_max": float(ratios.max()) if ratios.size else math.nan,
        "luggage_force": (float(np.abs(luggage[0].force).max()) if luggage else math.nan),
        "luggage_travel_rear": float(luggage[0].travel[1]) if luggage else math.nan,
        "offset_force": m.static.worst_offset_force() if m.static.offsets else math.nan,
    }


def state_robust_constraints(plant: Plant, K: Array
                             ) -> tuple[dict[str, float], dict[str, float]]:
    """``(constraints, summary)`` of ``u = -K x`` for ``plant``'s ``[robustness]`` limits
    (no constraint where none is set; the summary always)."""
    m = state_robust_measures(plant, K)
    return robustness_constraints(m, plant.scenario.robustness), robust_summary(m)


def state_robust_jacobian(plant: Plant, K: Array, dK: Array
                          ) -> tuple[dict[str, float], list[Array]]:
    """:func:`state_robust_constraints`' constraints and their Jacobian rows along ``dK``
    (p, 2, 12) [per decade of each weight], by forward differences in the gain
    (``K + FD_STEP dK_j``: exact to first order, no design made again), the disk margin's at
    the frequencies of its dips alone (its least point is stationary in the frequency, so
    to first order the change of the margin is the change of the curve there), the
    saturated stability's at the slowest saturated case alone (likewise, a minimum), the
    gain stability's at the slowest actuator-gain case alone (as
    :func:`~halfcar_tune.study.problem.gain_solve.lqg_plant_solver`'s)."""
    limits = plant.scenario.robustness
    m0 = state_robust_measures(plant, K)
    base = robustness_constraints(m0, limits)
    if not base:
        return {}, []
    if max(base.values()) <= -SCREEN:
        return base, [np.zeros(dK.shape[0]) for _ in base]
    static = limits.load_travel_ratio is not None or limits.load_force is not None or (
        limits.offset_force is not None)
    dips = m0.disk_margin.dips or None
    # the constraints that hold a slowest case move with that case alone, to first order
    # (a minimum over cases); without their limit, no case is needed
    slow_gain, slow_sat = slowest_gain_case(m0), slowest_saturated_case(m0)
    cases = (() if limits.max_time_constant is None else (slow_gain,) if slow_gain else None)
    saturated = (() if limits.max_saturated_time_constant is None
                 else (slow_sat,) if slow_sat else None)
    cols = []
    for j in range(dK.shape[0]):
        m = state_feedback_robustness(plant.car, K + FD_STEP * dK[j], static=static,
                                      actuator_bandwidth=plant.scenario.actuator.bandwidth,
                                      dips=dips, cases=cases, saturated=saturated)
        c = robustness_constraints(m, limits)
        cols.append([(c[k] - base[k]) / FD_STEP for k in base])
    J = np.array(cols).T  # (constraints, p)
    return base, [np.asarray(row, dtype=float) for row in J]
