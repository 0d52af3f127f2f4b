"""The yardstick ladder as text: LMI bound <= direct-gain optimum <= best design of the search, and
for an LQG run LMI bound <= sampled state feedback <= output feedback <= best LQG design."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from halfcar_tune.study.yardsticks.direct import DirectGain

if TYPE_CHECKING:
    from halfcar_tune.study.yardsticks.sensor_bounds import SensorBounds

__all__ = ["ORDER_TOLERANCE", "ladder_lines", "sensor_ladder_lines"]

ORDER_TOLERANCE = 1e-4
"""Relative excess below which a rung still counts as at most the next (the bound's own
accuracy)."""


def _order(low: float, high: float) -> str:
    return "<=" if low <= high * (1 + ORDER_TOLERANCE) else "> (out of order!)"


def ladder_lines(best: float, bound: float | None, direct: DirectGain | None, *,
                 comfort: str = "raw", table3_bound: float | None = None) -> list[str]:
    """Lines placing the best feasible design's comfort ``best`` [-] against the LMI bound
    (any linear feedback, road states included: with ``table3_bound`` given, ``bound`` is
    the one that holds the x90 caps too) and the direct-gain optimum (plant states only),
    each as a ratio to the bound; then, labelled, the Table 3 bound alone. Each ``<=`` is
    checked, never assumed; with ``comfort="wk"`` there is no bound (the LMI bound is on
    the raw accelerations)."""
    if not math.isfinite(best):
        return []
    if bound is None or not bound > 0:
        why = ("no LMI bound exists for the Wk-weighted comfort measure" if comfort == "wk"
               else "no LMI bound computed for this scenario")
        lines = [f"best feasible comfort {best:.4g} ({why})"]
        if direct is not None and direct.status == "feasible":
            lines.append(f"direct-gain optimum {direct.comfort:.5g} {_order(direct.comfort, best)} "
                         f"best design of the search {best:.5g}")
        return lines
    name = "LMI bound with the x90 caps" if table3_bound is not None else "LMI bound"
    lines = [f"best feasible comfort {best:.4g} is {best / bound:.3f} x the {name} "
             f"{bound:.4g} (any linear feedback, road states included)"]
    if direct is not None and direct.status == "feasible":
        lines.append(
            f"the ladder: {name} {bound:.5g} (1) {_order(bound, direct.comfort)} direct-gain "
            f"optimum {direct.comfort:.5g} ({direct.comfort / bound:.3f} x; a 2 x 12 gain on "
            f"the plant states, spectral abscissa {direct.spectral_abscissa:.3g} 1/s) "
            f"{_order(direct.comfort, best)} best design of the search {best:.5g} "
            f"({best / bound:.3f} x; {best / direct.comfort:.3f} x the direct rung)")
    if table3_bound is not None and table3_bound > 0:
        lines.append(f"(the Table 3 bound alone, which relaxes the x90 caps too: "
                     f"{table3_bound:.5g} {_order(table3_bound, bound)} {bound:.5g}; the best "
                     f"design is {best / table3_bound:.3f} x it)")
    return lines


def sensor_ladder_lines(best: float, bound: float | None, sb: SensorBounds | None,
                        same_weights_state: float = math.nan) -> list[str]:
    """Lines placing the best feasible LQG design's comfort ``best`` [-] against the LMI
    bound (continuous, the whole state), the sampled state-feedback bound (the whole state
    at the sample rate, with the delay) and the output-feedback bound (any controller of the
    sensors), each ``<=`` checked; then what each step of information costs, and the best
    design's weights as continuous state feedback. Without ``sb`` (Wk comfort) only the
    best comfort is given."""
    if not math.isfinite(best):
        return []
    if sb is None:
        return [f"best feasible LQG comfort {best:.4g} (no output-feedback bound for the "
                "Wk-weighted comfort measure)"]
    st, of = sb.state, sb.sensors
    ref = bound if bound is not None and bound > 0 else st.comfort
    rate = (f"{st.sample_rate:g} Hz, {st.delay_samples} sample"
            f"{'' if st.delay_samples == 1 else 's'} of delay")
    rungs = []
    if bound is not None and bound > 0:
        rungs.append(f"LMI bound {bound:.5g} (1; continuous, the whole state)")
        rungs.append(_order(bound, st.comfort))
    caps = (", with the travel, tyre and saturation caps" if sb.caps else "")
    rungs += [f"sampled state feedback {st.comfort:.5g} ({st.comfort / ref:.3f} x; the whole "
              f"state at {rate}{caps})", _order(st.comfort, of.comfort),
              f"output-feedback bound {of.comfort:.5g} ({of.comfort / ref:.3f} x; any "
              f"controller of the {len(sb.sensor_names)} sensors)", _order(of.comfort, best),
              f"best LQG design {best:.5g} ({best / ref:.3f} x)"]
    lines = ["the ladder: " + " ".join(rungs)]
    rest = ("the structural buildability limits (damping, step force), the weights' LQG "
            "structure and the search" if sb.caps else
            "the weights' LQG structure and the search")
    costs = [f"the sensors' noise and what they miss {100 * (of.comfort / st.comfort - 1):.1f} % "
             "(the output-feedback bound over the sampled state-feedback bound: the best "
             "controller of each kind)",
             f"{rest} {100 * (best / of.comfort - 1):.1f} %"]
    if bound is not None and bound > 0:
        first = "the buildability caps, sampling and delay" if sb.caps else "sampling and delay"
        costs.insert(0, f"{first} {100 * (st.comfort / bound - 1):.2f} %")
    lines.append("what each step costs: " + "; ".join(costs))
    if math.isfinite(same_weights_state):
        lines.append(f"the best LQG design's weights as continuous state feedback (every "
                     f"state measured, no sampling): comfort {same_weights_state:.4g}, so its "
                     f"sensors and sampling cost {100 * (best / same_weights_state - 1):.1f} % "
                     "(this design's LQG comfort over the same weights' continuous state "
                     "feedback: one weight set, not the best of each kind as in the step "
                     "costs above)")
    return lines
