"""The yardsticks of a scenario with sensors: what the sampling and the sensors cost.

Two bounds of :mod:`~halfcar_tune.compute.of_bound` on the scenario's sampled plant (its
sensors, rate, delay and actuator), each the least comfort [-] under the Table 3 caps over
every causal controller with that information:

* ``state``: the whole design state (plant, road filter, delay states) read exactly at the
  sample rate, with the computation delay;
* ``sensors``: the scenario's sensors with their noise.

Both hold the Table 3 limits and the buildability limits that are x90 caps (the suspension
travels, the tyre deflections and each force's saturation cap, :func:`bound_caps`); the
structural buildability limits (damping, step force, gains) are not imposed, so both stay
valid lower bounds of every design that meets them.

With the continuous LMI bound below them and the best LQG design above, they make the
ladder of a sensors run (:func:`~halfcar_tune.output.ladder.sensor_ladder_lines`). They take
a fraction of a second, so they are computed when needed and never cached.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.compute.of_bound import OutputFeedbackBound, output_feedback_bound
from halfcar_tune.study.problem.objectives import force_limits, sampled_plant, saturation_x90

__all__ = ["SensorBounds", "bound_caps", "sensor_bounds"]


@dataclass(frozen=True)
class SensorBounds:
    """The sampled state-feedback bound and the output-feedback bound of one scenario."""

    state: OutputFeedbackBound
    sensors: OutputFeedbackBound
    sensor_names: tuple[str, ...]
    caps: dict[str, float]
    """The x90 caps beyond Table 3 that both hold [SI units] (empty without buildability
    limits)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready data (``bound --json``)."""
        return {"sensors": list(self.sensor_names), "caps": dict(self.caps),
                "sampled_state": _as_dict(self.state),
                "output_feedback": _as_dict(self.sensors)}


def _as_dict(b: OutputFeedbackBound) -> dict[str, Any]:
    return {"information": b.information, "sample_rate": b.sample_rate,
            "delay_samples": b.delay_samples, "comfort": b.comfort,
            "achieved_comfort": b.achieved_comfort, "achieved_feasible": b.achieved_feasible,
            "x90": dict(b.x90), "multipliers": dict(b.multipliers), "status": b.status}


def bound_caps(plant: Plant) -> dict[str, float]:
    """The x90 caps [SI units] of ``plant``'s buildability limits: ``[limits] travel1 ...
    tyre2`` and, with ``saturation_probability``, each force's saturation x90."""
    b = plant.scenario.buildable
    caps = {v: float(limit) for v, limit in b.response_limits}
    if b.saturation_probability is not None:
        for v, fmax in zip(("f1", "f2"), force_limits(plant), strict=True):
            caps[v] = saturation_x90(fmax, b.saturation_probability)
    return caps


def sensor_bounds(plant: Plant) -> SensorBounds | None:
    """Both bounds of ``plant``'s scenario (raw comfort), or None without ``[sensors]`` or
    with operating conditions (the LQG controller is not measured on those).

    Raises
    ------
    SolverError
        A bound's maximisation fails at its start.
    """
    s = plant.scenario
    if s.sensors is None or s.conditions is not None:
        return None
    sp = sampled_plant(plant)
    caps = bound_caps(plant)
    return SensorBounds(
        state=output_feedback_bound(sp, s.limits, scenario=s.name, information="state",
                                    caps=caps),
        sensors=output_feedback_bound(sp, s.limits, scenario=s.name, information="sensors",
                                      caps=caps),
        sensor_names=sp.meas.names, caps=caps)
