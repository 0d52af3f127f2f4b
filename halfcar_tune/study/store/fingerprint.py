"""The identity of a study's model: every resolved number a trial's result depends on.

A study stores the identity of its scenario *after calibration* (every vehicle, road, limit,
weight and search-bound value, and the delay realisation's order), so that a resume on
another model (the same scenario name with another speed, say) is refused instead of adding
trials computed on a different car to the study.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict
from typing import Any

from optuna.distributions import BaseDistribution, FloatDistribution

from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.errors import HalfcarError, StudyError
from halfcar_tune.model.buildable import Buildable
from halfcar_tune.model.conditions import Condition, ConditionSet
from halfcar_tune.model.hardware import Actuator, Stops
from halfcar_tune.model.lqg_structure import LqgStructure
from halfcar_tune.model.road import RoadParams
from halfcar_tune.model.robustness import Robustness
from halfcar_tune.model.scenario import Limits, Scenario, VelocityWeights, Weights
from halfcar_tune.model.sensors import SensorSet
from halfcar_tune.model.vehicle import VehicleParams

__all__ = [
    "HARDWARE_KEYS",
    "RELATIVE_TOLERANCE",
    "conditions_identity",
    "digest",
    "first_difference",
    "hardware_identity",
    "model_identity",
    "records_hardware",
    "scenario_from_identity",
]

RELATIVE_TOLERANCE = 1e-9
"""Values closer than this (relative) are the same: a calibration recomputed on another
machine may differ in the last bits."""


HARDWARE_KEYS = ("actuator.max_force", "actuator.bandwidth", "stops.travel1", "stops.travel2",
                 "stops.stiffness", "hardware")
"""The identity's fields of the hardware the time-domain verification simulates (the
scenario's ``[actuator]`` and ``[stops]`` as declared, None where not); ``hardware`` is the
marker that the identity records them (absent in a study made before it did)."""


def _number(v: Any) -> Any:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return v
    return float(v)  # JSON keeps a float exactly


def model_identity(plant: Plant, distributions: dict[str, BaseDistribution],
                   controller: str = "state") -> dict[str, Any]:
    """Flat ``{"road.speed": 20.0, ...}`` of the calibrated scenario and the search box; with
    ``controller="lqg"`` also ``controller`` (absent for a state-feedback study, which is
    never resumed as an LQG one); and, last, the hardware the designs are verified on
    (:func:`hardware_identity`), so that a verdict can never be read for another car."""
    s = plant.scenario
    out: dict[str, Any] = {}
    for group, obj in (("vehicle", s.vehicle), ("road", s.road), ("limits", s.limits),
                       ("weights", s.weights), ("velocity_weights", s.velocity_weights)):
        for k, v in asdict(obj).items():
            out[f"{group}.{k}"] = _number(v)
    for name, d in distributions.items():
        assert isinstance(d, FloatDistribution)
        out[f"bounds.{name}"] = [_number(d.low), _number(d.high)]
    delay = plant.aug.blocks["delay"]
    out["model.delay_states"] = delay.stop - delay.start
    if s.conditions is not None:
        out.update(conditions_identity(plant))
    if s.buildable.any:  # absent without buildability limits: older identities stay as they were
        for k, v in s.buildable.as_dict().items():
            out[f"buildable.{k}"] = _number(v)
    if s.robustness.any:  # absent without robustness limits: older identities stay as they were
        for k, v in s.robustness.as_dict().items():
            out[f"robustness.{k}"] = _number(v)
    if s.sensors is not None:  # absent without [sensors]: older identities stay as they were
        out["sensors.sample_rate"] = _number(s.sensors.sample_rate)
        out["sensors.delay_samples"] = s.sensors.delay_samples
        out["sensors.names"] = list(s.sensors.names)
        for name, density in s.sensors.noise:
            out[f"sensors.noise.{name}"] = _number(density)
    if controller != "state":
        out["controller"] = controller
        if s.lqg.any:  # absent for the plain LQG: older identities stay as they were
            for k, v in s.lqg.as_dict().items():
                out[f"lqg.{k}"] = _number(v)
    out.update(hardware_identity(s))
    return out


def hardware_identity(scenario: Scenario) -> dict[str, Any]:
    """The fields :data:`HARDWARE_KEYS` of a scenario: its ``[actuator]`` (``max_force`` [N],
    ``bandwidth`` [Hz]) and ``[stops]`` (``travel1``, ``travel2`` [m], ``stiffness`` [N/m])
    as declared (None where not), and the marker ``hardware = 1``."""
    a, st = scenario.actuator, scenario.stops
    return {
        "actuator.max_force": None if a.max_force is None else _number(a.max_force),
        "actuator.bandwidth": None if a.bandwidth is None else _number(a.bandwidth),
        "stops.travel1": None if st is None else _number(st.travel1),
        "stops.travel2": None if st is None else _number(st.travel2),
        "stops.stiffness": None if st is None or st.stiffness is None else _number(st.stiffness),
        "hardware": 1,
    }


def records_hardware(identity: Any) -> bool:
    """Whether a stored identity records the hardware (made by this version or adopted)."""
    return isinstance(identity, dict) and identity.get("hardware") == 1


def conditions_identity(plant: Plant) -> dict[str, Any]:
    """The operating conditions of a robust scenario as resolved values: ``conditions`` (the
    names, the nominal first) and ``condition.<name>.vehicle.<field>`` and
    ``condition.<name>.road.<field>`` of every condition after the nominal (its calibrated
    ``gd_n0`` inherited or overridden). Empty for a nominal scenario, whose identity is
    therefore what it was before conditions existed."""
    from halfcar_tune.compute.robust import prepare_robust

    if plant.scenario.conditions is None:
        return {}
    rp = prepare_robust(plant)
    out: dict[str, Any] = {"conditions": list(rp.names)}
    for name, p in zip(rp.names[1:], rp.plants[1:], strict=True):
        for group, obj in (("vehicle", p.scenario.vehicle), ("road", p.scenario.road)):
            for k, v in asdict(obj).items():
                out[f"condition.{name}.{group}.{k}"] = _number(v)
    return out


def digest(identity: dict[str, Any]) -> str:
    """A short hex digest of an identity."""
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float | int) and isinstance(b, float | int):
        return math.isclose(a, b, rel_tol=RELATIVE_TOLERANCE, abs_tol=0.0)
    return bool(a == b)


def first_difference(stored: dict[str, Any], current: dict[str, Any]
                     ) -> tuple[str, Any, Any] | None:
    """The first field (in ``current``'s order) whose values differ, with both values."""
    for key in [*current, *(k for k in stored if k not in current)]:
        if not _same(stored.get(key), current.get(key)):
            return key, stored.get(key), current.get(key)
    return None


_GROUPS: dict[str, Any] = {"vehicle": VehicleParams, "road": RoadParams, "limits": Limits,
                           "weights": Weights, "velocity_weights": VelocityWeights}


def scenario_from_identity(identity: dict[str, Any], *, name: str, description: str = "",
                           limits_preset: str = "paper") -> Scenario:
    """The (already calibrated) scenario an identity describes, for reports of a study; with
    its hardware when the identity records it (:func:`records_hardware`), else with no lag
    and no stops (check :func:`records_hardware` before simulating it).

    Raises
    ------
    StudyError
        The identity is not one this version can rebuild (a field is missing, unknown or
        invalid); the message names it.
    """
    values: dict[str, dict[str, Any]] = {g: {} for g in _GROUPS}
    bounds = []
    overrides: dict[str, dict[str, list[tuple[str, float]]]] = {}
    for key, v in identity.items():
        group, _, field_name = key.partition(".")
        if group in values:
            values[group][field_name] = v
        elif group == "bounds" and isinstance(v, list) and len(v) == 2:
            bounds.append((field_name.removeprefix("w_"), float(v[0]), float(v[1])))
        elif group == "condition":  # condition.<name>.<vehicle|road>.<field>; a name may
            head, part, f = field_name.rsplit(".", 2)  # hold dots, the rest cannot
            overrides.setdefault(head, {"vehicle": [], "road": []}).setdefault(
                part, []).append((f, v))
    try:
        parts = {g: cls(**values[g]) for g, cls in _GROUPS.items()}
        conditions = None
        names = identity.get("conditions")
        if isinstance(names, list) and names:
            conditions = ConditionSet((Condition(str(names[0])), *(
                Condition(str(n), vehicle=tuple(overrides.get(n, {}).get("vehicle", [])),
                          road=tuple(overrides.get(n, {}).get("road", [])))
                for n in names[1:])))
        sensors = None
        if "sensors.names" in identity:
            sensors = SensorSet(
                noise=tuple((str(n), identity[f"sensors.noise.{n}"])
                            for n in identity["sensors.names"]),
                sample_rate=identity["sensors.sample_rate"],
                delay_samples=identity["sensors.delay_samples"])
        extra: dict[str, Any] = {}
        build = {k.partition(".")[2]: v for k, v in identity.items()
                 if k.startswith("buildable.")}
        if build:
            extra["buildable"] = Buildable(**build)
        robust = {k.partition(".")[2]: v for k, v in identity.items()
                  if k.startswith("robustness.")}
        if robust:
            extra["robustness"] = Robustness(**robust)
        lqg = {k.partition(".")[2]: v for k, v in identity.items() if k.startswith("lqg.")}
        if lqg:
            extra["lqg"] = LqgStructure(**lqg)
        extra["actuator"] = Actuator(max_force=identity.get("actuator.max_force"),
                                     bandwidth=identity.get("actuator.bandwidth"))
        if identity.get("stops.travel1") is not None:
            extra["stops"] = Stops(travel1=identity["stops.travel1"],
                                   travel2=identity["stops.travel2"],
                                   stiffness=identity.get("stops.stiffness"))
        return Scenario(name=name, description=description, calibration=None,
                        search_bounds=tuple(bounds), limits_preset=limits_preset,
                        conditions=conditions, sensors=sensors, **parts, **extra)
    except (TypeError, KeyError, HalfcarError) as exc:
        raise StudyError(f"the study's stored model cannot be rebuilt: {exc}") from None
