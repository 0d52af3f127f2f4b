"""A study's Pareto front: which trials are feasible, which points are non-dominated, and the
front's quality, its hypervolume, measured with moocore.

The reference point is (1, 1, 1): every objective at its limit (comfort and force at their
Table 3 limits, handling at the loss of tyre contact). Only feasible designs count; a point
that does not dominate the reference point adds nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import optuna
from numpy.typing import NDArray
from optuna.trial import FrozenTrial, TrialState

__all__ = ["PARETO_BLOCK", "REFERENCE_POINT", "FrontQuality", "hypervolume",
           "hypervolume_history", "is_feasible", "pareto_mask"]

REFERENCE_POINT = (1.0, 1.0, 1.0)


def is_feasible(t: FrozenTrial) -> bool:
    """A COMPLETE trial with constraints, every one <= 0."""
    c = t.constraints
    return t.state == TrialState.COMPLETE and bool(c) and all(v <= 0 for v in c.values())


PARETO_BLOCK = 256
"""Rows :func:`pareto_mask` compares with the front at once."""


def pareto_mask(points: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Rows of ``points`` (all objectives minimised) that no other row dominates.

    Row ``j`` dominates row ``i`` when it is no worse in every objective and better in one.
    Duplicates do not dominate each other.

    The rows are taken in lexicographic order, in blocks of :data:`PARETO_BLOCK`: a row can
    only be dominated by a row before it in that order, and then by a non-dominated one
    (dominance is transitive), so each block is compared with the front found so far and with
    itself, not with every row.
    """
    p = np.asarray(points, dtype=float)
    n = p.shape[0]
    keep = np.zeros(n, dtype=bool)
    if n == 0:
        return keep
    order = np.lexsort(p.T[::-1])
    front = p[:0]
    for lo in range(0, n, PARETO_BLOCK):
        idx = order[lo:lo + PARETO_BLOCK]
        block = p[idx]
        others = np.concatenate([front, block])
        le = np.all(others[None, :, :] <= block[:, None, :], axis=2)
        lt = np.any(others[None, :, :] < block[:, None, :], axis=2)
        ok = ~np.any(le & lt, axis=1)
        keep[idx[ok]] = True
        front = np.concatenate([front, block[ok]])
    return keep


def hypervolume(points: NDArray[np.float64] | Sequence[Sequence[float]],
                reference: Sequence[float] = REFERENCE_POINT) -> float:
    """Hypervolume dominated by ``points`` (rows, all objectives minimised) up to
    ``reference``; 0 for no point."""
    import moocore

    p = np.asarray(points, dtype=float).reshape(-1, len(reference))
    p = p[np.all(np.isfinite(p), axis=1) & np.all(p < np.asarray(reference), axis=1)]
    if p.size == 0:
        return 0.0
    return float(moocore.hypervolume(p, ref=np.asarray(reference, dtype=float)))


def hypervolume_history(points: NDArray[np.float64], feasible: NDArray[np.bool_],
                        reference: Sequence[float] = REFERENCE_POINT) -> NDArray[np.float64]:
    """Hypervolume of the feasible points among the first ``k`` rows, for every ``k``."""
    out = np.zeros(len(points))
    current = 0.0
    kept: list[NDArray[np.float64]] = []
    for k, (row, ok) in enumerate(zip(np.asarray(points, dtype=float), feasible, strict=True)):
        if ok and np.all(np.isfinite(row)) and np.all(row < np.asarray(reference)):
            kept.append(row)
            current = hypervolume(np.array(kept), reference)
        out[k] = current
    return out


@dataclass(frozen=True)
class FrontQuality:
    """How good, and how costly, a study's search was."""

    hypervolume: float | None
    """Of the feasible front, reference point (1, 1, 1) (None in penalty mode)."""
    refined: int
    """Complete trials that are local refinements."""
    evaluations: int
    """Design evaluations spent: one per trial plus every refinement's inner evaluations."""

    @classmethod
    def of(cls, study: optuna.Study) -> FrontQuality:
        trials = study.get_trials(deepcopy=False)
        done = [t for t in trials if t.state.is_finished()]
        inner = sum(int(t.user_attrs.get("evaluations", 0)) for t in done)
        inner += sum(int(v.get("evaluations", 0)) for k, v in study.user_attrs.items()
                     if k.startswith("refine:") and isinstance(v, dict))
        refined = sum(t.state == TrialState.COMPLETE and "refine_key" in t.user_attrs
                      for t in done)
        hv = None
        if len(study.directions) == 3:
            feas = [t.values for t in done if is_feasible(t)]
            hv = hypervolume(feas)
        return cls(hv, refined, len(done) + inner)
