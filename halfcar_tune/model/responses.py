"""The names of the responses every evaluation computes, with their units and meanings.

Model-layer vocabulary shared by the scenario (its limits and calibration name responses) and
by the computation (:mod:`halfcar_tune.compute.augmented` builds one output row per name).
"""

from __future__ import annotations

__all__ = ["DESCRIPTIONS", "TABLE3_VARIABLES", "UNITS", "VARIABLES"]

TABLE3_VARIABLES: tuple[str, ...] = (
    "x", "theta", "xp1", "xp2", "xt1", "xt2", "xp1_acc", "xp2_acc", "f1", "f2",
)
"""The ten variables of Tables 3 to 5, in the paper's order."""

VARIABLES: tuple[str, ...] = (
    *TABLE3_VARIABLES,
    "tyre1", "tyre2", "travel1", "travel2", "xp1_acc_wk", "xp2_acc_wk",
)
"""Every evaluated response: Table 3's ten, tyre deflections ``xt - y``, suspension travels
``(x +- b theta) - xt`` and the Wk-weighted passenger accelerations."""

UNITS: dict[str, str] = {
    "x": "m", "theta": "rad", "xp1": "m", "xp2": "m", "xt1": "m", "xt2": "m",
    "xp1_acc": "m/s^2", "xp2_acc": "m/s^2", "f1": "N", "f2": "N", "tyre1": "m", "tyre2": "m",
    "travel1": "m", "travel2": "m", "xp1_acc_wk": "m/s^2", "xp2_acc_wk": "m/s^2",
}
"""SI unit of each response."""

DESCRIPTIONS: dict[str, str] = {
    "x": "body bounce: vertical displacement of the body's centre of mass (every "
         "displacement is absolute, from static equilibrium, positive up)",
    "theta": "body pitch angle, positive nose-up",
    "xp1": "driver seat: absolute vertical displacement of the front passenger mass",
    "xp2": "rear passenger seat: absolute vertical displacement of the rear passenger mass",
    "xt1": "front axle: absolute vertical displacement of the front unsprung mass (not the "
           "tyre deflection)",
    "xt2": "rear axle: absolute vertical displacement of the rear unsprung mass (not the "
           "tyre deflection)",
    "xp1_acc": "driver seat vertical acceleration",
    "xp2_acc": "rear passenger seat vertical acceleration",
    "f1": "front actuator force",
    "f2": "rear actuator force",
    "tyre1": "front tyre deflection xt1 - y1 (axle minus road height)",
    "tyre2": "rear tyre deflection xt2 - y2 (axle minus road height)",
    "travel1": "front suspension travel (x + b1 theta) - xt1 (body at the axle minus axle)",
    "travel2": "rear suspension travel (x - b2 theta) - xt2 (body at the axle minus axle)",
    "xp1_acc_wk": "driver seat acceleration, ISO 2631-1 Wk-weighted",
    "xp2_acc_wk": "rear passenger seat acceleration, ISO 2631-1 Wk-weighted",
}
"""What each response is, in words (the legend of the reports, summaries and CSV units)."""
