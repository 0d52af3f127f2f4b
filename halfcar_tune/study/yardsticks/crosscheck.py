"""Cross-checks of designs: the state-feedback H2 problem as an SDP (cvxpy) against the
Riccati design, for given weights or a study's feasible Pareto front.

A row passes when the SDP is optimal, its gain agrees with the Riccati gain to
:data:`GAIN_TOLERANCE` and its cost with ``tr(Bw' P Bw)`` to :data:`COST_TOLERANCE`
(:func:`halfcar_tune.compute.h2_crosscheck.h2_crosscheck`; cvxpy is imported only when a design is
checked). A design or solver failure is the row's status and reason, never an exception.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from halfcar_tune.compute.evaluate import Plant, make_design, prepare
from halfcar_tune.errors import DesignError, SolverError
from halfcar_tune.model.scenario import Weights

if TYPE_CHECKING:
    import optuna

__all__ = ["COST_TOLERANCE", "GAIN_TOLERANCE", "CrosscheckRow", "crosscheck_design",
           "crosscheck_designs", "crosscheck_study", "gain_designs_left_out"]

GAIN_TOLERANCE = 1e-3
"""Largest relative difference ``||K_sdp - K||_F / ||K||_F`` of a passing cross-check."""
COST_TOLERANCE = 1e-5
"""Largest relative difference of the H2 cost from ``tr(Bw' P Bw)`` of a passing
cross-check."""


@dataclass(frozen=True)
class CrosscheckRow:
    """The cross-check of one design: the H2 SDP against its Riccati gain."""

    name: str
    """``trial N`` for a study's design, else ``Table 5 CM``/``Table 5 ADM``/``given
    weights``."""
    trial: int | None
    """The design's trial number in its study (None for a design not from a study)."""
    status: str
    """The SDP's status (``optimal``, ``infeasible``, ``optimal_inaccurate``, ...), or
    ``solver failed`` or ``no design`` when there was none."""
    gain_rel_diff: float
    """``||K_sdp - K_lqr||_F / ||K_lqr||_F`` [-]; NaN unless the SDP was solved."""
    cost_rel_diff: float
    """``|tr W - tr(Bw' P Bw)| / tr(Bw' P Bw)`` [-]; NaN unless the SDP was solved."""
    reason: str
    """Why the design did not pass (empty when it did)."""

    @property
    def passed(self) -> bool:
        """Solved to optimality, and gain and cost within :data:`GAIN_TOLERANCE` and
        :data:`COST_TOLERANCE`."""
        return not self.reason

    def as_json(self) -> dict[str, Any]:
        """The row as JSON-ready data (NaN as None), with ``passed``."""
        out: dict[str, Any] = {k: (None if isinstance(v, float) and math.isnan(v) else v)
                               for k, v in asdict(self).items()}
        out["passed"] = self.passed
        return out


def crosscheck_design(plant: Plant, method: str, weights: Weights, *, name: str,
                      trial: int | None = None) -> CrosscheckRow:
    """Cross-check one design; a design or solver failure becomes the row's status and
    reason (never an exception), so that a list of designs is checked whole."""
    from halfcar_tune.compute.h2_crosscheck import h2_crosscheck

    nan = math.nan
    try:
        design = make_design(plant, method, weights)
    except DesignError as exc:
        return CrosscheckRow(name, trial, "no design", nan, nan, " ".join(str(exc).split()))
    try:
        r = h2_crosscheck(plant, design)
    except SolverError as exc:
        return CrosscheckRow(name, trial, "solver failed", nan, nan,
                             " ".join(str(exc).split()))
    if r.status != "optimal":
        reason = f"the SDP ended with status {r.status!r}"
    elif not r.gain_rel_diff <= GAIN_TOLERANCE:
        reason = f"gain differs by {r.gain_rel_diff:.3g} (tolerance {GAIN_TOLERANCE:g})"
    elif not r.cost_rel_diff <= COST_TOLERANCE:
        reason = f"cost differs by {r.cost_rel_diff:.3g} (tolerance {COST_TOLERANCE:g})"
    else:
        reason = ""
    return CrosscheckRow(name, trial, r.status, r.gain_rel_diff, r.cost_rel_diff, reason)


def crosscheck_designs(plant: Plant, method: str, designs: Mapping[str, Weights]
                       ) -> list[CrosscheckRow]:
    """H2-SDP against Riccati for each named weight set, one row each."""
    return [crosscheck_design(plant, method, w, name=name) for name, w in designs.items()]


def crosscheck_study(study: optuna.Study) -> tuple[str, list[CrosscheckRow]]:
    """The study's method and the cross-check of each Bryson design of its feasible Pareto
    front (in order of comfort), one row each, named ``trial N`` (a gain design is left out:
    its weighting is matched to its gain, ``Q - N R^-1 N' = 0``, and its H2 cost is zero,
    so there is no SDP optimum to compare; :func:`gain_designs_left_out` names them)."""
    from halfcar_tune.study.store.opening import study_scenario
    from halfcar_tune.study.tables.results import pareto_frame, row_weights, trials_frame

    method = str(study.user_attrs.get("method", "adm"))
    plant = prepare(study_scenario(study))
    front = pareto_frame(trials_frame(study))
    rows = []
    for _, r in front.iterrows():
        number = int(r["number"])
        if r.get("weighting") == "gain":
            continue
        w = row_weights(r)
        rows.append(crosscheck_design(plant, method, w, name=f"trial {number}", trial=number))
    return method, rows


def gain_designs_left_out(study: optuna.Study) -> list[int]:
    """The trial numbers of the gain designs on the study's front, which
    :func:`crosscheck_study` leaves out."""
    from halfcar_tune.study.tables.results import pareto_frame, trials_frame

    front = pareto_frame(trials_frame(study))
    if "weighting" not in front:
        return []
    return [int(n) for n in front.loc[front["weighting"] == "gain", "number"]]


# ----------------------------------------------------------------------------- robust yardstick
