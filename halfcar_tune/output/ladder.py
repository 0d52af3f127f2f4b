"""The yardstick ladder as text: LMI bound <= direct-gain optimum <= best weight design."""

from __future__ import annotations

import math

from halfcar_tune.study.yardsticks.direct import DirectGain

__all__ = ["ORDER_TOLERANCE", "ladder_lines"]

ORDER_TOLERANCE = 1e-4
"""Relative excess below which a rung still counts as at most the next (the bound's own
accuracy)."""


def _order(low: float, high: float) -> str:
    return "<=" if low <= high * (1 + ORDER_TOLERANCE) else "> (out of order!)"


def ladder_lines(best: float, bound: float | None, direct: DirectGain | None, *,
                 comfort: str = "raw") -> list[str]:
    """Lines placing the best feasible weight design's comfort ``best`` [-] against the LMI
    bound (any linear feedback, road states included) and the direct-gain optimum (plant
    states only), each as a ratio to the bound. Each ``<=`` is checked, never assumed; with
    ``comfort="wk"`` there is no bound (the LMI bound is on the raw accelerations)."""
    if not math.isfinite(best):
        return []
    if bound is None or not bound > 0:
        why = ("no LMI bound exists for the Wk-weighted comfort measure" if comfort == "wk"
               else "no LMI bound computed for this scenario")
        lines = [f"best feasible comfort {best:.4g} ({why})"]
        if direct is not None and direct.status == "feasible":
            lines.append(f"direct-gain optimum {direct.comfort:.5g} {_order(direct.comfort, best)} "
                         f"best weight design {best:.5g}")
        return lines
    lines = [f"best feasible comfort {best:.4g} is {best / bound:.3f} x the LMI bound "
             f"{bound:.4g} (any linear feedback, road states included)"]
    if direct is not None and direct.status == "feasible":
        lines.append(
            f"the ladder: LMI bound {bound:.5g} (1) {_order(bound, direct.comfort)} direct-gain "
            f"optimum {direct.comfort:.5g} ({direct.comfort / bound:.3f} x; a 2 x 12 gain on "
            f"the plant states, spectral abscissa {direct.spectral_abscissa:.3g} 1/s) "
            f"{_order(direct.comfort, best)} best weight design {best:.5g} "
            f"({best / bound:.3f} x)")
    return lines
