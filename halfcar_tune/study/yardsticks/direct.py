"""The direct-gain certificate: the 2 x 12 gain itself optimised, as ``systune`` tunes a
fixed-structure controller.

The LMI bound may use the road states, which the paper's controller cannot see, so it is not
tight for the paper's information structure. Here the feedback is ``u = -K x`` on the twelve
plant states only (the information every weight design has), and the 24 entries of ``K`` are
searched directly under **every limit the search holds** (:func:`measure_gain`: exactly the
constraints of a search trial, Table 3, the x90 caps, damping, step and noise force,
saturation and the ``[robustness]`` limits), by the search's own gain solve
(:func:`~halfcar_tune.study.problem.gain_solve.solve_gain`: SLSQP with exact gradients in
staged margins), from several starts (Table 5 and the best designs of a study). So

    LMI bound <= direct-gain optimum <= best design of the search,

the first gap being what road information (and the limits the bound relaxes) would add and
the second what the search's parametrisation and its single gain solve cost (the optimum
found is local, so the middle rung is an upper estimate of the best fixed gain, and a lower
one of nothing).

On a scenario with operating conditions (:func:`direct_gain_robust`) the one gain is measured
on every condition: worst-case comfort, every condition's Table 3 limits and a stability
margin on every condition (:data:`STABILITY_MARGIN`), by SLSQP with forward differences; the
largest per-condition LMI bound is then the lowest rung.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.evaluate import Plant, make_design
from halfcar_tune.compute.robust import RobustPlant, evaluate_gain_robust, prepare_robust
from halfcar_tune.compute.weighting import GainSpec, gain_design
from halfcar_tune.errors import HalfcarError
from halfcar_tune.model.scenario import Weights
from halfcar_tune.study.problem.gain_solve import gain_scale, plant_solver, solve_gain
from halfcar_tune.study.problem.local_solve import local_solve
from halfcar_tune.study.problem.objectives import (
    TrialMeasures,
    design,
    measure_design,
    robust_measures,
)

__all__ = ["STABILITY_MARGIN", "DirectGain", "direct_gain", "direct_gain_robust",
           "measure_gain", "measure_gain_robust"]

STABILITY_MARGIN = 0.1
"""Required decay rate of every closed-loop plant mode on every condition of the robust
variant [1/s] (the nominal rung holds the search's limits instead)."""
MAX_ITERATIONS = 60
"""SLSQP iterations per start of the robust variant (each: one gradient of 25
evaluations)."""


@dataclass(frozen=True)
class DirectGain:
    """The best gain found and how."""

    scenario: str
    """Name of the scenario."""
    status: str
    """``feasible`` (a gain meeting every limit and the margin was found) or ``infeasible``."""
    comfort: float
    """Comfort of the gain [-] (NaN if infeasible)."""
    x90: dict[str, float]
    """x90 of every response under the gain [SI units] (empty if infeasible)."""
    gain: list[list[float]]
    """``K`` [N per state unit], rows f1, f2; columns the plant states (empty if
    infeasible)."""
    spectral_abscissa: float
    """Largest real part of the closed-loop plant eigenvalues [1/s] (NaN if infeasible)."""
    evaluations: int
    """Design evaluations spent."""
    starts: int
    """Start designs given."""

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data (NaN as None): the cache's entry, ``direct --json``."""
        return {
            "scenario": self.scenario, "status": self.status,
            "comfort": None if math.isnan(self.comfort) else self.comfort,
            "x90": dict(self.x90), "gain": [list(row) for row in self.gain],
            "spectral_abscissa": (None if math.isnan(self.spectral_abscissa)
                                  else self.spectral_abscissa),
            "evaluations": self.evaluations, "starts": self.starts,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DirectGain:
        """The result from :meth:`to_dict`'s data (also the cache entries written before, which
        had NaN where this writes None).

        Raises
        ------
        ValueError
            A key is missing or a value has the wrong type (the caller recomputes).
        """
        if not isinstance(data, Mapping):
            raise ValueError("a direct-gain entry is not a mapping")
        missing = [k for k in cls.__dataclass_fields__ if k not in data]
        if missing:
            raise ValueError(f"a direct-gain entry lacks {', '.join(missing)}")
        scenario, status = data["scenario"], data["status"]
        if not isinstance(scenario, str) or not isinstance(status, str):
            raise ValueError("a direct-gain entry's scenario and status are not text")
        x90, gain = data["x90"], data["gain"]
        if not isinstance(x90, Mapping) or not isinstance(gain, list) or not all(
                isinstance(row, list) for row in gain):
            raise ValueError("a direct-gain entry's x90 or gain has the wrong shape")
        evaluations, starts = data["evaluations"], data["starts"]
        if not all(isinstance(v, int) and not isinstance(v, bool)
                   for v in (evaluations, starts)):
            raise ValueError("a direct-gain entry's counts are not integers")
        return cls(scenario=scenario, status=status, comfort=_number(data["comfort"]),
                   x90={str(k): _number(v) for k, v in x90.items()},
                   gain=[[_number(v) for v in row] for row in gain],
                   spectral_abscissa=_number(data["spectral_abscissa"]),
                   evaluations=evaluations, starts=starts)


def _number(value: Any) -> float:
    """A JSON number (None for NaN) as a float; ValueError for anything else."""
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"not a number: {value!r}")
    return float(value)


def measure_gain(plant: Plant, K: NDArray[np.float64], comfort: str = "raw"
                 ) -> TrialMeasures | None:
    """Objectives and every constraint a search trial holds (:func:`~halfcar_tune.study.
    problem.objectives.measure_design` of the gain's design), of ``u = -K x``. None if the
    loop is unstable or cannot be evaluated."""
    try:
        d = gain_design(plant.car, np.asarray(K, dtype=float), np.eye(K.shape[0]))
        return measure_design(plant, d, comfort=comfort)
    except HalfcarError:
        return None


def measure_gain_robust(rp: RobustPlant, K: NDArray[np.float64], comfort: str = "raw"
                        ) -> TrialMeasures | None:
    """Worst-case objectives and every condition's constraints of ``u = -K x``, plus
    ``stability``: the largest spectral abscissa over the conditions over the margin, plus
    one. None if the loop is unstable on a condition."""
    try:
        ev = evaluate_gain_robust(rp, K)
    except HalfcarError:
        return None
    m = robust_measures(rp, ev, comfort=comfort)
    return replace(m, constraints={**m.constraints,
                                   "stability": ev.spectral_abscissa / STABILITY_MARGIN + 1.0})


def direct_gain_robust(plant: Plant, start_weights: Sequence[Weights], *, method: str = "adm",
                       comfort: str = "raw") -> DirectGain:
    """:func:`direct_gain` on every operating condition at once: one ``K`` minimising the
    worst-case comfort under every condition's limits and the stability margin on every
    condition (``plant`` is the nominal plant of a scenario with conditions)."""
    rp = prepare_robust(plant)
    return _direct(plant, start_weights, method,
                   lambda K: measure_gain_robust(rp, K, comfort))


def direct_gain(plant: Plant, start_weights: Sequence[Weights | GainSpec], *,
                method: str = "adm", comfort: str = "raw") -> DirectGain:
    """Optimise ``K`` under every limit of the search from the designs of ``start_weights``
    (weights, or gain designs); keep the best feasible gain (a feasible start counts)."""
    best: tuple[float, NDArray[np.float64]] | None = None
    evaluations = 0
    solver = plant_solver(plant, comfort)
    for w in start_weights:
        try:
            d0 = design(plant, method, w)
        except HalfcarError:
            continue
        assert d0.problem is not None
        m0 = solver[0](d0)
        evaluations += 1
        if m0 is not None and m0.feasible and (best is None or m0.comfort < best[0]):
            best = (m0.comfort, d0.K)
        r = solve_gain(d0.K, d0.problem.R, *solver)
        evaluations += r.evaluations
        if r.K is not None and (best is None or r.value < best[0]):
            best = (r.value, r.K)
    if best is None:
        return DirectGain(plant.scenario.name, "infeasible", math.nan, {}, [], math.nan,
                          evaluations, len(start_weights))
    m = measure_gain(plant, best[1], comfort)
    assert m is not None
    return DirectGain(plant.scenario.name, "feasible", m.comfort, m.x90, best[1].tolist(),
                      m.spectral_abscissa, evaluations, len(start_weights))


def _direct(plant: Plant, start_weights: Sequence[Weights], method: str,
            measure_k: Callable[[NDArray[np.float64]], TrialMeasures | None]) -> DirectGain:
    """The robust variant's solve (:func:`direct_gain_robust`): SLSQP with forward
    differences over ``K`` scaled by each start's entries."""
    best: tuple[float, NDArray[np.float64]] | None = None
    evaluations = 0
    for w in start_weights:
        try:
            K0 = make_design(plant, method, w).K
        except HalfcarError:
            continue
        scale = gain_scale(K0)

        def gain(x: NDArray[np.float64], K0: NDArray[np.float64] = K0,
                 scale: NDArray[np.float64] = scale) -> NDArray[np.float64]:
            return K0 + x.reshape(K0.shape) * scale

        def meas(x: NDArray[np.float64], gain: Any = gain) -> TrialMeasures | None:
            return measure_k(gain(x))

        x0 = np.zeros(K0.size)
        m0 = meas(x0)
        if m0 is None:
            continue
        if m0.feasible and (best is None or m0.comfort < best[0]):
            best = (m0.comfort, K0)
        if not m0.feasible:
            evaluations += 1
            continue  # SLSQP needs a feasible start for its best-feasible record
        r = local_solve(meas, x0, [(-5.0, 5.0)] * K0.size, "comfort", {},
                        max_iterations=MAX_ITERATIONS)
        evaluations += r.evaluations
        if r.x is not None and (best is None or r.value < best[0]):
            best = (r.value, gain(r.x))
    if best is None:
        return DirectGain(plant.scenario.name, "infeasible", math.nan, {}, [], math.nan,
                          evaluations, len(start_weights))
    m = measure_k(best[1])
    assert m is not None
    return DirectGain(plant.scenario.name, "feasible", m.comfort, m.x90, best[1].tolist(),
                      m.spectral_abscissa, evaluations, len(start_weights))
