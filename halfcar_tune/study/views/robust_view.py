"""The report's view across operating conditions: chosen designs evaluated on every condition.

For a study on a scenario with ``[[conditions]]`` the report sets three designs side by side,
each made on the nominal plant and evaluated on every condition's own plant:

* ``Table 5 ADM`` (the scenario's weights);
* ``nominal best``: the best feasible comfort of a *nominal* study of the same nominal model
  in the same storage (a study whose stored model equals the nominal condition's, same
  method and comfort measure), or, if there is none, computed here: the local comfort solve
  of :mod:`halfcar_tune.study.engine.refine` from Table 5 on the nominal plant alone (30 SLSQP
  iterations, as a study's first refinement);
* ``robust best``: the study's feasible design of least worst-case comfort.

Each gets its x90 / limit on every condition and Table 3 variable (the heat map), its comfort
at the nominal condition and its worst case, so the reader sees what robustness costs at the
nominal point and how far the nominally tuned design falls outside its limits off-nominal.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
import optuna
import pandas as pd
from numpy.typing import NDArray
from optuna.distributions import BaseDistribution, FloatDistribution

from halfcar_tune.compute.evaluate import Plant, prepare
from halfcar_tune.compute.robust import evaluate_robust_design, prepare_robust
from halfcar_tune.errors import HalfcarError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.problem.config import DEFAULT_BOUNDS
from halfcar_tune.study.problem.design_spec import DesignSpec
from halfcar_tune.study.problem.local_solve import MAX_ITERATIONS, local_solve
from halfcar_tune.study.problem.objectives import OBJECTIVES, robust_measures
from halfcar_tune.study.problem.objectives import design as objectives_design
from halfcar_tune.study.store.fingerprint import first_difference, model_identity
from halfcar_tune.study.tables.results import row_design, trials_frame
from halfcar_tune.study.yardsticks.direct import DirectGain
from halfcar_tune.study.yardsticks.yardstick import (
    RobustBound,
    cached_robust_bound,
    robust_direct_after_run,
)

__all__ = ["RobustDesignView", "RobustView", "collect_robust_view", "nominal_best"]


@dataclass(frozen=True)
class RobustDesignView:
    """One design (made on the nominal plant) on every condition."""

    label: str
    """``Table 5 ADM``, ``nominal best`` or ``robust best``."""
    source: str
    """Where the design comes from (``the scenario's weights``, ``study S, trial N``,
    ``computed: ...``)."""
    weights: DesignSpec
    """The ten Table 5 weights [-], or a gain design's gain."""
    ratios: NDArray[np.float64]
    """x90 / limit [-], one row per condition (in :attr:`RobustView.conditions` order), one
    column per Table 3 variable (in :data:`~halfcar_tune.model.scenario.TABLE3_VARIABLES`
    order)."""
    nominal: Mapping[str, float]
    """``comfort, handling, force`` at the nominal condition [-]."""
    worst: Mapping[str, float]
    """``comfort, handling, force``: the worst case over the conditions [-]."""
    worst_condition: Mapping[str, str]
    """Per objective, the condition where it is worst."""

    @property
    def failing(self) -> tuple[int, int]:
        """(conditions with an exceeded limit, conditions in all)."""
        return int(np.sum(np.any(self.ratios > 1.0, axis=1))), int(self.ratios.shape[0])

    @property
    def largest_ratio(self) -> tuple[float, int, int]:
        """The largest x90 / limit and its (condition, variable) indices."""
        i, j = np.unravel_index(int(np.argmax(self.ratios)), self.ratios.shape)
        return float(self.ratios[i, j]), int(i), int(j)


@dataclass(frozen=True)
class RobustView:
    """The designs of the report on every operating condition, and the robust yardstick."""

    conditions: tuple[str, ...]
    """Condition names, the nominal first."""
    designs: tuple[RobustDesignView, ...]
    bound: RobustBound
    """The per-condition LMI bounds in the cache (some may be ``not computed``)."""
    direct: DirectGain | None = None
    """The cached direct-gain optimum over every condition, checked (None if not computed
    or if it failed its check and could not be recomputed)."""
    direct_notes: tuple[str, ...] = ()
    """Where :attr:`direct` came from and how it was checked, one line each."""


def _view(rp_plant: Plant, method: str, comfort: str, label: str, source: str,
          weights: DesignSpec, controller: str = "state") -> RobustDesignView:
    rp = prepare_robust(rp_plant)
    limits = rp.nominal.scenario.limits.as_dict()
    if controller == "lqg":  # the sampled controller on each condition (measure_lqg)
        m = objectives.measure(rp_plant, method, weights, comfort=comfort, controller="lqg")
        x90s: list[Mapping[str, float]] = [m.conditions[n].x90 for n in rp.names]
    else:
        ev = evaluate_robust_design(rp, objectives_design(rp.nominal, method, weights))
        m = robust_measures(rp, ev, comfort=comfort)
        x90s = list(ev.x90)
    ratios = np.array([[x90[v] / limits[v] for v in TABLE3_VARIABLES] for x90 in x90s])
    nominal = m.conditions[rp.names[0]]
    return RobustDesignView(
        label=label, source=source, weights=weights, ratios=ratios,
        nominal={k: float(getattr(nominal, k)) for k in OBJECTIVES},
        worst={k: float(getattr(m, k)) for k in OBJECTIVES},
        worst_condition={k: m.worst_condition[k] for k in OBJECTIVES})


def _nominal_study_best(storage: optuna.storages.BaseStorage, nominal: Plant, method: str,
                        comfort: str) -> tuple[str, DesignSpec] | None:
    """The best feasible comfort of a nominal study of this nominal model in ``storage``."""
    dists: dict[str, BaseDistribution] = {
        f"w_{n}": FloatDistribution(*DEFAULT_BOUNDS, log=True) for n in TABLE3_VARIABLES}
    want = model_identity(nominal, dists)
    best: tuple[float, str, DesignSpec] | None = None
    for summary in optuna.get_all_study_summaries(storage=storage):
        attrs = summary.user_attrs
        model = attrs.get("model")
        if (not isinstance(model, dict) or attrs.get("method") != method
                or attrs.get("comfort", "raw") != comfort
                or first_difference(model, want) is not None):
            continue
        study = optuna.load_study(study_name=summary.study_name, storage=storage)
        feas = trials_frame(study)
        feas = feas[feas["feasible"]]
        if feas.empty:
            continue
        row = feas.loc[feas["comfort"].idxmin()]
        if best is None or float(row["comfort"]) < best[0]:
            best = (float(row["comfort"]),
                    f"nominal study {summary.study_name!r}, trial {int(row['number'])}",
                    row_design(row))
    return None if best is None else (best[1], best[2])


def nominal_best(nominal: Plant, method: str, comfort: str,
                 storage: optuna.storages.BaseStorage | None = None) -> tuple[str, DesignSpec]:
    """The nominally tuned design: from a nominal study in ``storage`` if there is one, else
    computed (the comfort solve from the scenario's weights on the nominal plant alone).
    Returns its source and weights."""
    if storage is not None:
        hit = _nominal_study_best(storage, nominal, method, comfort)
        if hit is not None:
            return hit
    w0 = nominal.scenario.weights
    lo, hi = (math.log10(b) for b in DEFAULT_BOUNDS)

    def meas(x: NDArray[np.float64]) -> objectives.TrialMeasures | None:
        w = Weights(**{n: float(10.0 ** v) for n, v in zip(TABLE3_VARIABLES, x, strict=True)})
        try:
            return objectives.measure(nominal, method, w, comfort=comfort)
        except HalfcarError:
            return None

    x0 = np.array([math.log10(max(min(getattr(w0, n), 10**hi), 10**lo))
                   for n in TABLE3_VARIABLES])
    r = local_solve(meas, x0, [(lo, hi)] * len(TABLE3_VARIABLES), "comfort", {},
                    max_iterations=MAX_ITERATIONS)
    if r.x is None:
        return "computed: no improvement on the scenario's weights", w0
    w = Weights(**{n: float(10.0 ** v) for n, v in zip(TABLE3_VARIABLES, r.x, strict=True)})
    return (f"computed: comfort solve from Table 5 on the nominal plant ({MAX_ITERATIONS} "
            "SLSQP iterations; no nominal study of this model in the storage)", w)


def collect_robust_view(study: optuna.Study, plant: Plant, method: str, comfort: str,
                        trials: pd.DataFrame | None = None, controller: str = "state"
                        ) -> RobustView:
    """The report's view across the conditions of ``study`` (whose nominal plant is
    ``plant``): Table 5, the nominally tuned design and the robust best on every condition.
    Of an LQG study (``controller="lqg"``) each design's sampled controller, scheduled on
    each condition's speed; a design unstable on a condition is left out (its trial's
    fail reason names the condition), and the nominally tuned design is a state feedback's,
    so it is not shown."""
    rp = prepare_robust(plant)
    nominal_plant = prepare(replace(plant.scenario, conditions=None))
    trials = trials_frame(study) if trials is None else trials
    candidates: list[tuple[str, str, DesignSpec]] = [
        (f"Table 5 {method.upper()}", "the scenario's weights", plant.scenario.weights)]
    if controller != "lqg":
        source, w = nominal_best(nominal_plant, method, comfort, study._storage)
        candidates.append(("nominal best", source, w))
    feas = trials[trials["feasible"]]
    if not feas.empty:
        row = feas.loc[feas["comfort"].idxmin()]
        candidates.append(("robust best", f"this study, trial {int(row['number'])}",
                           row_design(row)))
    designs = []
    for label, source, w in candidates:
        try:
            designs.append(_view(plant, method, comfort, label, source, w, controller))
        except HalfcarError:
            if controller != "lqg":
                raise
    rb = cached_robust_bound(plant)
    top = rb.largest
    direct = robust_direct_after_run(plant, trials, method=method, comfort=comfort,
                                     bound=top.comfort if top is not None else math.nan)
    return RobustView(rp.names, tuple(designs), rb, direct.result, direct.notes)
