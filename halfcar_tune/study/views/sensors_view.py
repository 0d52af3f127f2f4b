"""What the report of an LQG study shows about its sensors: the set, the ladder of
information, and what the sensors cost each front design.

A design's *sensor cost* is its comfort as the sampled LQG controller (what the study
stored) over the comfort of the same weights as the continuous state-feedback design, every
state measured exactly (:func:`~halfcar_tune.study.problem.objectives.measure` with
``controller="state"``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.errors import DesignError, EvaluationError
from halfcar_tune.model.sensors import SENSORS
from halfcar_tune.study.problem.design_spec import as_state_feedback
from halfcar_tune.study.problem.objectives import measure
from halfcar_tune.study.tables.results import row_design
from halfcar_tune.study.yardsticks.sensor_bounds import SensorBounds, sensor_bounds

__all__ = ["SensorCost", "SensorView", "collect_sensor_view"]


@dataclass(frozen=True)
class SensorCost:
    """One design's comfort with its sensors and with every state measured."""

    label: str
    trial: int
    lqg_comfort: float
    """As the sampled LQG controller (stored) [-]."""
    state_comfort: float
    """The same weights as continuous state feedback [-] (NaN if that design fails)."""

    @property
    def ratio(self) -> float:
        """``lqg_comfort / state_comfort`` [-]."""
        return self.lqg_comfort / self.state_comfort


@dataclass(frozen=True)
class SensorView:
    """The sensors section of an LQG study's report."""

    sensors: tuple[tuple[str, float, str, str], ...]
    """Per sensor: name, noise density, its unit, what it measures."""
    sample_rate: float
    """[Hz]."""
    delay_samples: int
    actuator_bandwidth: float | None
    """[Hz]; None for an ideal force source."""
    bounds: SensorBounds | None
    """None for the Wk comfort measure."""
    lmi_bound: float | None
    """The continuous state-feedback LMI bound [-], if computed and feasible."""
    best: float
    """Best feasible LQG comfort of the study [-] (NaN if none)."""
    chosen: tuple[SensorCost, ...]
    """The report's chosen designs."""
    front_ratios: tuple[float, ...]
    """:attr:`SensorCost.ratio` of every design of the feasible front (finite ones)."""


def _cost(plant: Plant, method: str, comfort: str, label: str, row: pd.Series) -> SensorCost:
    try:
        state = measure(plant, method, as_state_feedback(row_design(row)), comfort=comfort,
                        controller="state").comfort
    except (DesignError, EvaluationError):
        state = math.nan
    return SensorCost(label, int(row["number"]), float(row["comfort"]), state)


def collect_sensor_view(plant: Plant, method: str, comfort: str, front: pd.DataFrame,
                        chosen: dict[str, int], *, lmi_bound: float | None,
                        best: float) -> SensorView | None:
    """The view of ``plant``'s sensors (None without ``[sensors]``).

    Parameters
    ----------
    front : DataFrame
        The study's feasible Pareto front (``pareto_frame``).
    chosen : dict
        Label -> trial number of the report's chosen designs (each on the front).
    """
    s = plant.scenario
    if s.sensors is None:
        return None
    sensors = tuple((n, d, SENSORS[n].density_unit, SENSORS[n].description)
                    for n, d in s.sensors.noise)
    # every front design measured once as state feedback; the chosen ones are on the front
    costs = {int(r["number"]): _cost(plant, method, comfort, "", r)
             for _, r in front.iterrows()}
    picked = tuple(dataclasses.replace(costs[n], label=label)
                   for label, n in chosen.items() if n in costs)
    ratios = [c.ratio for c in costs.values()]
    return SensorView(
        sensors=sensors, sample_rate=float(s.sensors.sample_rate),
        delay_samples=s.sensors.delay_samples, actuator_bandwidth=s.actuator.bandwidth,
        bounds=sensor_bounds(plant) if comfort == "raw" else None, lmi_bound=lmi_bound,
        best=best, chosen=picked,
        front_ratios=tuple(float(r) for r in ratios if np.isfinite(r)))
