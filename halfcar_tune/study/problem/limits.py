"""Every limit a scenario holds its designs to, by the name of the table row it bounds.

The constraints of :mod:`~halfcar_tune.study.problem.objectives` as limits on the values the
tables show: an x90 of :data:`~halfcar_tune.compute.augmented.VARIABLES` (the Table 3
limits, the travel and tyre limits of ``[limits]``, and the force x90 at which an actuator
saturates ``[buildable] saturation_probability`` of the time), and a gain measure of
:data:`~halfcar_tune.study.tables.results.GAIN_COLUMNS` (``min_damping``, the steady force
after the road step, the force from sensor noise). Where two limits bound one x90 (a force's
Table 3 limit and its saturation cap) the tighter is the one in force.
"""

from __future__ import annotations

from dataclasses import dataclass

from halfcar_tune.model.scenario import TABLE3_VARIABLES, Scenario
from halfcar_tune.study.problem.objectives import STEP_FORCE_MARGIN, saturation_x90

__all__ = ["LimitInForce", "limits_in_force"]


@dataclass(frozen=True)
class LimitInForce:
    """One limit on one shown value.

    Attributes
    ----------
    value : float
        The limit, in the SI unit of the value it bounds.
    kind : {"max", "min", "abs_max"}
        ``value <= limit``, ``value >= limit`` or ``|value| <= limit``.
    source : str
        Where the scenario sets it (``Table 3``, ``[limits] travel1``, ``[buildable]
        saturation_probability 0.01``, ...).
    """

    value: float
    kind: str
    source: str

    def holds(self, x: float) -> bool:
        """Whether ``x`` (a NaN never does) meets the limit."""
        if self.kind == "min":
            return bool(x >= self.value)
        if self.kind == "abs_max":
            return bool(abs(x) <= self.value)
        return bool(x <= self.value)

    def ratio(self, x: float) -> float:
        """``x / limit`` (``|x| / limit`` for an ``abs_max``): above 1 breaks a maximum, below 1
        a minimum [-]."""
        return (abs(x) if self.kind == "abs_max" else x) / self.value

    @property
    def text(self) -> str:
        """The limit as a table shows it: ``0.05`` (a maximum), ``min 0.05`` (a least value)
        or ``±450`` (a bound on the magnitude)."""
        return {"max": f"{self.value:.4g}", "min": f"min {self.value:.4g}",
                "abs_max": f"±{self.value:.4g}"}[self.kind]


def limits_in_force(scenario: Scenario) -> dict[str, LimitInForce]:
    """Every limit ``scenario`` holds a design to, by the name of the value it bounds (an
    x90 variable, or ``min_damping``, ``step_force_f1``, ... of the gain measures); a value
    without a limit has no entry."""
    lim = scenario.limits.as_dict()
    out = {v: LimitInForce(float(lim[v]), "max", "Table 3") for v in TABLE3_VARIABLES}
    b = scenario.buildable
    for v, value in b.response_limits:
        out[v] = LimitInForce(value, "max", f"[limits] {v}")
    fmax = scenario.actuator.force_limits(scenario.limits.f1, scenario.limits.f2)
    if b.saturation_probability is not None:
        for v, m in zip(("f1", "f2"), fmax, strict=True):
            cap = saturation_x90(m, b.saturation_probability)
            if cap < out[v].value:
                out[v] = LimitInForce(cap, "max", "[buildable] saturation_probability "
                                      f"{b.saturation_probability:g}")
    if b.min_damping is not None:
        out["min_damping"] = LimitInForce(float(b.min_damping), "min",
                                          "[buildable] min_damping")
    if b.step_height is not None:
        for i, m in enumerate(fmax):
            out[f"step_force_f{i + 1}"] = LimitInForce(
                STEP_FORCE_MARGIN * m, "abs_max",
                f"[buildable] step_height {b.step_height:g} m: {STEP_FORCE_MARGIN:g} x "
                "max_force")
    if b.noise_force is not None:
        for i in range(2):
            out[f"noise_force_f{i + 1}"] = LimitInForce(float(b.noise_force), "max",
                                                        "[buildable] noise_force")
    return out
