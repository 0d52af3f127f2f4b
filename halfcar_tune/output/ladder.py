"""The yardstick ladder as text: LMI bound <= direct-gain optimum <= best weight design."""

from __future__ import annotations

import math

from halfcar_tune.study.direct import DirectGain

__all__ = ["ladder_lines"]


def ladder_lines(best: float, bound: float | None, direct: DirectGain | None) -> list[str]:
    """Lines placing the best feasible weight design's comfort ``best`` against the LMI bound
    (any linear feedback, road states included) and the direct-gain optimum (plant states
    only), each as a ratio to the bound."""
    if not math.isfinite(best):
        return []
    if bound is None or not bound > 0:
        return [f"best feasible comfort {best:.4g} (no LMI bound computed for this scenario)"]
    lines = [f"best feasible comfort {best:.4g} is {best / bound:.3f} x the LMI bound "
             f"{bound:.4g} (any linear feedback, road states included)"]
    if direct is not None and direct.status == "feasible":
        lines.append(
            f"the ladder: LMI bound {bound:.5g} (1) <= direct-gain optimum {direct.comfort:.5g} "
            f"({direct.comfort / bound:.3f} x; a 2 x 12 gain on the plant states, spectral "
            f"abscissa {direct.spectral_abscissa:.3g} 1/s) <= best weight design {best:.5g} "
            f"({best / bound:.3f} x)")
    return lines
