"""The quality of a Pareto front: its hypervolume, measured with moocore.

The reference point is (1, 1, 1): every objective at its limit (comfort and force at their
Table 3 limits, handling at the loss of tyre contact). Only feasible designs count; a point
that does not dominate the reference point adds nothing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["REFERENCE_POINT", "hypervolume", "hypervolume_history"]

REFERENCE_POINT = (1.0, 1.0, 1.0)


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
