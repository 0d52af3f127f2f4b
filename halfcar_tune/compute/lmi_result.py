"""The LMI comfort bound's result, as a typed value that crosses modules without cvxpy.

:func:`halfcar_tune.compute.lmi.comfort_bound` computes it (and imports cvxpy); the bound
cache (:mod:`halfcar_tune.study.yardsticks.yardstick`), the run summary and the report read it
through this class alone, and its :meth:`BoundResult.to_dict` is the cache's and
``bound --json``'s plain-data form.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["BOUND_TOLERANCE", "BoundResult"]

BOUND_TOLERANCE = 1e-4
"""Relative accuracy of the reported bound. The solver stops at a relative gap of 1e-8 (1e-6
on a retry) on the variance; on the default scenario the bound's own gain, recomputed, came
out 8e-6 below the bound, so 1e-4 leaves a factor of ten. No feasible design's comfort is
below ``bound * (1 - BOUND_TOLERANCE)``."""


def _number(value: Any, name: str) -> float:
    """A JSON number, or None for NaN, as a float (bool and other types refused)."""
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name} is not a number: {value!r}")
    return float(value)


def _numbers(value: Any, name: str) -> dict[str, float]:
    if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
        raise ValueError(f"{name} is not a mapping of names to numbers")
    return {k: _number(v, f"{name}.{k}") for k, v in value.items()}


def _finite_or_none(value: float) -> float | None:
    return None if math.isnan(value) else value


@dataclass(frozen=True)
class BoundResult:
    """The LMI bound on comfort: the least ``max(xp1_acc, xp2_acc) x90 / acc_limit`` [-] that
    any linear static feedback of the augmented state (road states included) reaches under
    every other Table 3 limit."""

    scenario: str
    """Name of the scenario the bound is for."""
    status: str
    """The SDP's status (``optimal``), or ``infeasible (...)`` when no linear feedback meets
    the limits."""
    feasible: bool
    comfort: float
    """The bound [-] (NaN if infeasible)."""
    x90: dict[str, float]
    """x90 of the Table 3 variables under the bound design's gain, recomputed with the
    Lyapunov equation and checked against the limits [SI units] (empty if infeasible)."""
    achieved_comfort: float
    """Comfort of that gain, recomputed [-]: the optimum lies in ``[comfort,
    achieved_comfort]`` (NaN if infeasible)."""
    relax: dict[str, float]
    """If infeasible: each single limit that, relaxed to the value given [SI unit of it],
    makes it feasible (NaN where that value did not converge)."""
    tolerance: float = BOUND_TOLERANCE
    """Relative accuracy of :attr:`comfort` [-]."""
    gain: NDArray[np.float64] | None = field(default=None, compare=False)
    """Gain over the bound model's state (plant states, then reduced road states) [N per
    state unit]; None if infeasible, and when read from the cache (which keeps
    :attr:`augmented_gain` instead)."""
    augmented_gain: NDArray[np.float64] | None = field(default=None, compare=False)
    """The same gain over the evaluation's augmented state ``[plant, road, delay]``,
    ``u = K z`` [N per state unit]; kept in the cache so that a cached bound is re-evaluated
    (Lyapunov) before it is printed. None if infeasible or unknown (an entry written before
    this field)."""

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data (NaN as None; :attr:`augmented_gain` when known, never
        :attr:`gain`): the cache's entry, ``bound --json``."""
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "status": self.status,
            "feasible": self.feasible,
            "comfort": _finite_or_none(self.comfort),
            "x90": dict(self.x90),
            "achieved_comfort": _finite_or_none(self.achieved_comfort),
            "tolerance": self.tolerance,
            "relax": {k: _finite_or_none(v) for k, v in self.relax.items()},
        }
        if self.augmented_gain is not None:
            out["augmented_gain"] = np.asarray(self.augmented_gain, dtype=float).tolist()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BoundResult:
        """The result from :meth:`to_dict`'s data (also the cache entries written before this
        class, which have the same keys).

        Raises
        ------
        ValueError
            A key is missing or a value has the wrong type (a damaged or foreign entry: the
            caller recomputes).
        """
        if not isinstance(data, Mapping):
            raise ValueError("a bound entry is not a mapping")
        try:
            scenario, status, feasible = data["scenario"], data["status"], data["feasible"]
            comfort, x90 = data["comfort"], data["x90"]
            achieved, relax = data["achieved_comfort"], data["relax"]
        except KeyError as exc:
            raise ValueError(f"a bound entry lacks {exc.args[0]!r}") from None
        if not isinstance(scenario, str) or not isinstance(status, str):
            raise ValueError("a bound entry's scenario and status are not text")
        if not isinstance(feasible, bool):
            raise ValueError(f"a bound entry's feasible is not true or false: {feasible!r}")
        out = cls(scenario=scenario, status=status, feasible=feasible,
                  comfort=_number(comfort, "comfort"), x90=_numbers(x90, "x90"),
                  achieved_comfort=_number(achieved, "achieved_comfort"),
                  relax=_numbers(relax, "relax"),
                  tolerance=_number(data.get("tolerance", BOUND_TOLERANCE), "tolerance"))
        if feasible and not out.comfort > 0:
            raise ValueError(f"a feasible bound entry has comfort {comfort!r}")
        gain = data.get("augmented_gain")
        if gain is not None:
            if not isinstance(gain, list) or not all(
                    isinstance(row, list) and all(not isinstance(v, bool)
                                                  and isinstance(v, int | float) for v in row)
                    for row in gain):
                raise ValueError("a bound entry's augmented_gain is not rows of numbers")
            K = np.array(gain, dtype=float)
            if K.ndim != 2 or K.shape[0] != 2 or not np.isfinite(K).all():
                raise ValueError("a bound entry's augmented_gain is not a finite 2 x n matrix")
            out = replace(out, augmented_gain=K)
        return out
