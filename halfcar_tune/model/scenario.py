"""Scenarios: one TOML file holding a vehicle, a road, the design limits and the weights.

A scenario file has the tables ``[vehicle]`` (overrides of the Nomenclature), ``[road]``,
``[limits]`` (a ``preset`` and/or per-variable values), ``[weights]`` (Table 5 overrides),
optionally ``[velocity_weights]`` (diagonal Q entries on the rate states) and ``[calibration]``
(scale ``Gd(n0)`` so that one passive x90 equals a target), ``[[conditions]]`` (operating
conditions of a robust search, :mod:`halfcar_tune.model.conditions`), ``[sensors]`` (a
sampled controller's measurements, :mod:`halfcar_tune.model.sensors`), and ``[actuator]`` and
``[stops]`` (force limit, lag and end-stops for the time-domain verification,
:mod:`halfcar_tune.model.hardware`) and ``[buildable]`` (with the ``travel1, travel2, tyre1,
tyre2`` keys of ``[limits]``: the limits beyond Table 3, :mod:`halfcar_tune.model.buildable`).
Unknown keys are errors.

The ``[calibration]`` rule (docs/scenarios.md): the calibration defines a *road*. By default
(``reference = "paper"``) the passive x90 is computed on the paper's car (the default
``[vehicle]``) at :data:`REFERENCE_SPEED` (20 m/s) on the scenario's road shape, and the
``Gd(n0)`` found is the road of the scenario whatever its own car and speed: a copied ``paper``
scenario with a heavier car or at 30 m/s is evaluated on the paper's road (``Gd(n0)``
1.659e-05 m^3), not on one rescaled for that car. ``reference = "scenario"`` asks for the
other meaning, the passive x90 of the scenario's own car at its own speed (then the road
depends on the car). The bundled scenarios use the paper's car at 20 m/s, where both agree.
A ``TOML`` integer too large for a float (309 digits and more) is refused, naming its key.
"""

from __future__ import annotations

import os
import stat
import tomllib
from dataclasses import dataclass, field, fields, replace
from functools import cache, lru_cache
from importlib.resources import files
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from halfcar_tune.errors import HalfcarError, ParameterError, ScenarioError
from halfcar_tune.model._params import from_mapping, param, validate
from halfcar_tune.model.buildable import Buildable, parse_buildable
from halfcar_tune.model.conditions import ConditionSet, parse_conditions
from halfcar_tune.model.hardware import Actuator, Stops, parse_actuator, parse_stops
from halfcar_tune.model.lqg_structure import LqgStructure, parse_lqg_structure
from halfcar_tune.model.responses import TABLE3_VARIABLES, UNITS, VARIABLES
from halfcar_tune.model.road import RoadParams
from halfcar_tune.model.robustness import Robustness, parse_robustness
from halfcar_tune.model.sensors import SensorSet, parse_sensors
from halfcar_tune.model.vehicle import COORDINATES, GRAVITY, VehicleParams

__all__ = [
    "CALIBRATION_REFERENCES",
    "LIMIT_PRESETS",
    "REFERENCE_SPEED",
    "TABLE3_VARIABLES",
    "USER_SCENARIOS_DIR",
    "Calibration",
    "Limits",
    "Scenario",
    "VelocityWeights",
    "Weights",
    "bundled_scenario",
    "list_scenarios",
    "load_scenario",
    "scenario_descriptions",
    "shadowed_user_file",
]

USER_SCENARIOS_DIR = Path("studies")
"""The user's folder, relative to the working directory: scenario files of their own (read by
name when no bundled scenario has that name) and the default study database."""


@dataclass(frozen=True, slots=True)
class Limits:
    """Design limits of Table 3 on the 90 % bounds, SI units.

    The acceleration limit is printed "0.2% g"; the default reads it as 0.2 m/s^2
    (docs/paper-notes.md §8), the ``paper-literal`` preset as 0.002 g = 0.0196 m/s^2.
    """

    x: float = param(0.01, unit="m", doc="body bounce")
    theta: float = param(0.05, unit="rad", doc="body pitch")
    xp1: float = param(0.01, unit="m", doc="driver displacement")
    xp2: float = param(0.01, unit="m", doc="rear passenger displacement")
    xt1: float = param(0.05, unit="m", doc="front axle displacement")
    xt2: float = param(0.05, unit="m", doc="rear axle displacement")
    xp1_acc: float = param(0.2, unit="m/s^2", doc="driver acceleration")
    xp2_acc: float = param(0.2, unit="m/s^2", doc="rear passenger acceleration")
    f1: float = param(500.0, unit="N", doc="front actuator force")
    f2: float = param(500.0, unit="N", doc="rear actuator force")

    def __post_init__(self) -> None:
        validate(self)

    def as_dict(self) -> dict[str, float]:
        """Limits keyed by the Table 3 names (a shallow copy: ``asdict``'s deep copy costs a
        sixth of a design evaluation)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


LIMIT_PRESETS: dict[str, Limits] = {
    "paper": Limits(),
    "paper-literal": Limits(xp1_acc=0.002 * GRAVITY, xp2_acc=0.002 * GRAVITY),
}
"""Named limit sets: ``paper`` (accelerations 0.2 m/s^2) and ``paper-literal`` (0.2 % g)."""


@dataclass(frozen=True, slots=True)
class Weights:
    """Dimensionless design weights of Table 5, turned into Q, R, S by Bryson's rule."""

    x: float = param(1.0, unit="-", kind="nonnegative", doc="body bounce")
    theta: float = param(1.0, unit="-", kind="nonnegative", doc="body pitch")
    xp1: float = param(1.0, unit="-", kind="nonnegative", doc="driver displacement")
    xp2: float = param(6.0, unit="-", kind="nonnegative", doc="rear passenger displacement")
    xt1: float = param(1.0, unit="-", kind="nonnegative", doc="front axle displacement")
    xt2: float = param(3.0, unit="-", kind="nonnegative", doc="rear axle displacement")
    xp1_acc: float = param(1.0, unit="-", kind="nonnegative", doc="driver acceleration")
    xp2_acc: float = param(2.0, unit="-", kind="nonnegative", doc="rear passenger acceleration")
    f1: float = param(1.0, unit="-", kind="nonnegative", doc="front actuator force")
    f2: float = param(8.0, unit="-", kind="nonnegative", doc="rear actuator force")

    def __post_init__(self) -> None:
        validate(self)

    def as_dict(self) -> dict[str, float]:
        """Weights keyed by the Table 5 names."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_mapping(cls, values: dict[str, Any], *, base: Weights | None = None) -> Weights:
        """Weights from a partial mapping; missing names keep ``base`` (Table 5 by default)."""
        return from_mapping(cls, values, where="weights", base=base or cls())


@dataclass(frozen=True, slots=True)
class VelocityWeights:
    """Diagonal Q entries on the rate states [1/(m/s)^2 or 1/(rad/s)^2]; zero by default."""

    x_dot: float = param(0.0, unit="s^2/m^2", kind="nonnegative")
    theta_dot: float = param(0.0, unit="s^2/rad^2", kind="nonnegative")
    xp1_dot: float = param(0.0, unit="s^2/m^2", kind="nonnegative")
    xp2_dot: float = param(0.0, unit="s^2/m^2", kind="nonnegative")
    xt1_dot: float = param(0.0, unit="s^2/m^2", kind="nonnegative")
    xt2_dot: float = param(0.0, unit="s^2/m^2", kind="nonnegative")

    def __post_init__(self) -> None:
        validate(self)

    def as_tuple(self) -> tuple[float, ...]:
        """Entries in state order."""
        return tuple(getattr(self, f"{c}_dot") for c in COORDINATES)


REFERENCE_SPEED = 20.0
"""The speed [m/s] of the paper's car that a ``[calibration]`` with ``reference = "paper"``
is computed at (the paper gives none; its bundled scenarios assume 20 m/s)."""


PASSIVE_ZERO_RESPONSES: tuple[str, ...] = ("f1", "f2")
"""Responses that are exactly zero for the passive car (the actuator forces), so that no road
roughness can make their passive x90 equal a target."""


CALIBRATION_REFERENCES: dict[str, str] = {
    "paper": f"the paper's car at {REFERENCE_SPEED:g} m/s",
    "scenario": "this scenario's car and speed",
}
"""The cars a ``[calibration]`` can be computed on (``calibration.reference``)."""


@dataclass(frozen=True, slots=True)
class Calibration:
    """Scale the road's ``Gd(n0)`` so that the passive x90 of ``variable`` equals ``x90``.

    ``variable`` is one of :data:`~halfcar_tune.model.responses.VARIABLES` whose passive
    response is not identically zero (not ``f1`` or ``f2``); ``x90`` is in its SI unit
    (m, rad, m/s^2), positive and finite.

    ``reference`` is the car the passive x90 is computed on: ``"paper"`` (the default) the
    paper's car (the default :class:`~halfcar_tune.model.vehicle.VehicleParams`) at
    :data:`REFERENCE_SPEED` on the scenario's road shape, so that the calibration defines a
    road, and the scenario's own car and speed (a heavier car, 30 m/s) are evaluated on that
    same road; ``"scenario"`` the scenario's own car and speed (the road then depends on the
    car: a heavier car gets a rougher road so that its passive x90 is the target).
    """

    variable: str = "x"
    x90: float = param(7.7418e-3, unit="SI unit of the variable")
    reference: str = "paper"

    def __post_init__(self) -> None:
        validate(self)
        if not isinstance(self.variable, str):
            raise ParameterError(f"variable must be a string, got {self.variable!r}")
        if not isinstance(self.reference, str) or self.reference not in CALIBRATION_REFERENCES:
            known = " or ".join(f"{k!r} ({v})" for k, v in CALIBRATION_REFERENCES.items())
            raise ParameterError(f"reference must be {known}, got {self.reference!r}")
        if self.variable not in VARIABLES:
            raise ParameterError(f"variable: unknown variable {self.variable!r} (known: "
                                 f"{', '.join(VARIABLES)})")
        if self.variable in PASSIVE_ZERO_RESPONSES:
            raise ParameterError(
                f"variable: the passive x90 of {self.variable} is 0, so no road roughness can "
                f"give {self.x90:g} {UNITS[self.variable]}"
            )


@dataclass(frozen=True)
class Scenario:
    """A complete design problem: vehicle, road, limits and baseline weights."""

    name: str
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    road: RoadParams = field(default_factory=RoadParams)
    limits: Limits = field(default_factory=Limits)
    weights: Weights = field(default_factory=Weights)
    velocity_weights: VelocityWeights = field(default_factory=VelocityWeights)
    calibration: Calibration | None = None
    search_bounds: tuple[tuple[str, float, float], ...] = ()
    """Per-weight search bounds ``(name, low, high)`` overriding the default [1e-3, 1e3]."""
    limits_preset: str = "paper"
    description: str = ""
    source: str = ""
    conditions: ConditionSet | None = None
    """Operating conditions of a robust scenario (the nominal first), None for a nominal
    scenario (:mod:`halfcar_tune.model.conditions`)."""
    sensors: SensorSet | None = None
    """The sampled controller's sensors, rate and delay (``[sensors]``,
    :mod:`halfcar_tune.model.sensors`), None without one."""
    actuator: Actuator = field(default_factory=Actuator)
    """Actuator force limit and lag of the time-domain verification (``[actuator]``)."""
    stops: Stops | None = None
    """Suspension end-stops of the time-domain verification (``[stops]``), None: none."""
    buildable: Buildable = field(default_factory=Buildable)
    """Limits beyond Table 3 that keep a design buildable (the travel and tyre keys of
    ``[limits]`` and ``[buildable]``, :mod:`halfcar_tune.model.buildable`); all off by
    default."""
    robustness: Robustness = field(default_factory=Robustness)
    """Robustness limits (``[robustness]``, :mod:`halfcar_tune.model.robustness`): disk
    margin, slowest mode, static load and sensor offsets; all off by default."""
    lqg: LqgStructure = field(default_factory=LqgStructure)
    """The sampled LQG controller's robust structure (``[lqg]``,
    :mod:`halfcar_tune.model.lqg_structure`): loop-transfer recovery, washout, travel
    stiffness; the plain LQG controller by default."""

    def with_limits_preset(self, preset: str) -> Scenario:
        """The same scenario with another named limit set."""
        if preset not in LIMIT_PRESETS:
            raise ParameterError(
                f"unknown limits preset {preset!r} (known: {', '.join(LIMIT_PRESETS)})"
            )
        return replace(self, limits=LIMIT_PRESETS[preset], limits_preset=preset)


_TABLE_KEYS = ("vehicle", "road", "limits", "weights", "velocity_weights", "calibration",
               "search", "sensors", "actuator", "stops", "buildable", "robustness",
               "lqg")
"""Top-level keys of a scenario file that must be tables."""
_TOP_KEYS = {"name", "description", "conditions", "nominal_name", *_TABLE_KEYS}


def _parse_search(table: Any) -> tuple[tuple[str, float, float], ...]:
    if not isinstance(table, dict):
        raise ParameterError(f"search must be a table (got {table!r})")
    unknown = sorted(set(table) - {"bounds"})
    if unknown:
        raise ParameterError(f"unknown key search.{unknown[0]} (known: bounds)")
    bounds = table.get("bounds", {})
    if not isinstance(bounds, dict):
        raise ParameterError("search.bounds must be a table of name = [low, high]")
    out = []
    for name, pair in bounds.items():
        if name not in TABLE3_VARIABLES:
            raise ParameterError(f"unknown key search.bounds.{name} "
                                 f"(known: {', '.join(TABLE3_VARIABLES)})")
        ok = (isinstance(pair, list) and len(pair) == 2
              and all(isinstance(v, int | float) and not isinstance(v, bool) for v in pair))
        if not ok or not (0 < pair[0] < pair[1] < float("inf")):
            raise ParameterError(
                f"search.bounds.{name} must be [low, high] with 0 < low < high, got {pair!r}"
            )
        out.append((name, float(pair[0]), float(pair[1])))
    return tuple(out)


@cache
def _bundled_files() -> dict[str, Traversable]:
    """The bundled scenario files by name: package data ``halfcar_tune/scenarios/*.toml``
    (listed once per process: the package's files do not come and go)."""
    folder = files("halfcar_tune") / "scenarios"
    found = {f.name[:-5]: f for f in folder.iterdir() if f.name.endswith(".toml")}
    return dict(sorted(found.items()))


def bundled_scenario(name: str) -> Traversable | None:
    """The bundled scenario file ``name``, or None if there is none of that name."""
    return _bundled_files().get(name)


def list_scenarios() -> list[str]:
    """Names of the bundled scenarios (the package's own, whatever the working directory)."""
    return list(_bundled_files())


def _user_scenarios() -> list[str]:
    """Names of the scenario files in the working directory's ``studies/``."""
    try:
        return sorted(p.stem for p in USER_SCENARIOS_DIR.glob("*.toml") if p.is_file())
    except OSError:
        return []


def scenario_descriptions() -> dict[str, str]:
    """The one-line ``description`` of every bundled scenario, by name."""
    out = {}
    for name in list_scenarios():
        f = bundled_scenario(name)
        assert f is not None
        data = tomllib.loads(f.read_text(encoding="utf-8"))
        out[name] = " ".join(str(data.get("description", "")).split())
    return out


def shadowed_user_file(name: str | Path) -> Path | None:
    """The user's ``studies/NAME.toml`` that the bundled scenario ``name`` hides, if any.

    A bundled name always means the bundled scenario, so that ``paper`` is the same design
    problem in every folder (and the README's numbers hold); the user's file of that name is
    read only by its path.
    """
    name = str(name)
    user = USER_SCENARIOS_DIR / f"{name}.toml"
    if bundled_scenario(name) is not None and user.is_file():
        return user
    return None


def _resolve(name_or_path: str | Path) -> Path | Traversable:
    """The file of a scenario: a bundled scenario's name; a path as given; another name as
    ``studies/NAME.toml`` in the working directory."""
    name = os.fspath(name_or_path)  # no pathlib before the bundled names: evaluate() runs this
    bundled = _bundled_files().get(name)
    if bundled is not None:
        return bundled
    p = Path(name)
    if p.suffix == ".toml" or p.exists() or len(p.parts) > 1:
        if not p.is_file():
            raise ScenarioError(f"scenario file not found: {p}")
        return p
    candidate = USER_SCENARIOS_DIR / f"{p}.toml"
    if candidate.is_file():
        return candidate
    known = ", ".join(list_scenarios()) or "none"
    users = ", ".join(_user_scenarios())
    yours = f"; in {USER_SCENARIOS_DIR}/: {users}" if users else ""
    raise ScenarioError(f"unknown scenario {str(name_or_path)!r} (bundled: {known}{yours}; or "
                        f"a path to a .toml file)")


def load_scenario(name_or_path: str | Path | Scenario = "paper") -> Scenario:
    """Read a scenario by name or path.

    A name is a bundled scenario (:func:`list_scenarios`) or else a file ``studies/NAME.toml``
    in the working directory; anything with a ``.toml`` suffix or a folder part is a path.
    A file once read is kept (the same :class:`Scenario` object is returned) while the
    resolved file (device and inode), its modification time [ns] and size stay the same: a
    rewritten file is read again, unless the rewrite keeps its size within the file system's
    timestamp resolution (a few ms).

    Raises
    ------
    ScenarioError
        The file is missing or malformed; the message names the file and the culprit.
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    path = _resolve(name_or_path)
    if not isinstance(path, Path):  # a bundled file inside an archive: it cannot change
        return _read_scenario(path)
    try:
        st = os.stat(path)  # follows symbolic links: the file itself
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ScenarioError(f"{path}: not a regular file; a scenario is a .toml file")
    if st.st_size > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"{path}: {st.st_size} bytes, more than a scenario file may hold "
                            f"({MAX_SCENARIO_BYTES} bytes); not read")
    return _load_file(str(path), st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size)


@lru_cache(maxsize=64)
def _load_file(spelling: str, dev: int, ino: int, mtime_ns: int, size: int) -> Scenario:
    """The scenario of one version of one file.

    The arguments are the cache key: the file's identity (device and inode: the resolved
    file, whatever the spelling or symbolic links), its modification time [ns] and size [B],
    and ``spelling``, the path as given, which becomes the scenario's ``source``. One
    ``stat`` a call instead of resolving every folder of the path.
    """
    return _read_scenario(Path(spelling))


MAX_SCENARIO_BYTES = 1 << 20
"""The largest scenario file read [B] (1 MiB; the bundled ones are under 4 kB): a larger
file is refused before it is read (a 2 GB file took 4.2 GB of memory)."""


def _read_text(path: Path | Traversable) -> str:
    """The file's text, at most :data:`MAX_SCENARIO_BYTES` (a file that grew past it since
    its size was checked is refused)."""
    with path.open("rb") as f:
        raw = f.read(MAX_SCENARIO_BYTES + 1)
    if len(raw) > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"{path}: more than a scenario file may hold "
                            f"({MAX_SCENARIO_BYTES} bytes); not read")
    return raw.decode("utf-8")


def _read_scenario(path: Path | Traversable) -> Scenario:
    try:
        data = tomllib.loads(_read_text(path))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: malformed TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read: {exc}") from None
    try:
        _check_integers(data)
        return _parse(data, default_name=Path(path.name).stem, source=str(path))
    except HalfcarError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    except TypeError as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def _check_integers(value: Any, where: str = "") -> None:
    """Refuse an integer no float holds (TOML integers are unbounded: a 321-digit one would
    overflow where it is first used as a number), naming its key, ``table.key[index]``."""
    if isinstance(value, dict):
        for k, v in value.items():
            _check_integers(v, f"{where}.{k}" if where else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_integers(v, f"{where}[{i}]")
    elif isinstance(value, int) and not isinstance(value, bool):
        try:
            float(value)
        except OverflowError:
            digits = len(str(abs(value)))
            raise ParameterError(f"{where} is an integer of {digits} digits, too large for a "
                                 "number (at most about 1.8e308)") from None


def _parse(data: dict[str, Any], *, default_name: str, source: str) -> Scenario:
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ParameterError(f"unknown key {unknown[0]!r} (known: {', '.join(sorted(_TOP_KEYS))})")
    for key in _TABLE_KEYS:  # before any of them is read, so every one gets the same message
        if key in data and not isinstance(data[key], dict):
            raise ParameterError(f"{key} must be a table (got {data[key]!r})")
    limits_table = dict(data.get("limits", {}))
    buildable = parse_buildable(limits_table, data.get("buildable"))
    preset = limits_table.pop("preset", "paper")
    if preset not in LIMIT_PRESETS:
        raise ParameterError(
            f"limits.preset: unknown preset {preset!r} (known: {', '.join(LIMIT_PRESETS)})"
        )
    calibration = None
    if "calibration" in data:
        calibration = from_mapping(Calibration, data["calibration"], where="calibration")
    name = data.get("name", default_name)
    if not isinstance(name, str):
        raise ParameterError(f"name must be a string, got {name!r}")
    vehicle = from_mapping(VehicleParams, data.get("vehicle", {}), where="vehicle")
    road = from_mapping(RoadParams, data.get("road", {}), where="road")
    nominal_name = data.get("nominal_name", "nominal")
    if "nominal_name" in data and "conditions" not in data:
        raise ParameterError("nominal_name is given but there are no [[conditions]]")
    if not isinstance(nominal_name, str):
        raise ParameterError(f"nominal_name must be a string, got {nominal_name!r}")
    conditions = parse_conditions(data.get("conditions"), nominal_name=nominal_name,
                                  vehicle=vehicle, road=road)
    return Scenario(
        name=name,
        description=str(data.get("description", "")),
        vehicle=vehicle,
        road=road,
        conditions=conditions,
        limits=from_mapping(Limits, limits_table, where="limits", base=LIMIT_PRESETS[preset]),
        weights=from_mapping(Weights, data.get("weights", {}), where="weights"),
        velocity_weights=from_mapping(
            VelocityWeights, data.get("velocity_weights", {}), where="velocity_weights"
        ),
        calibration=calibration,
        search_bounds=_parse_search(data.get("search", {})),
        limits_preset=preset,
        source=source,
        sensors=parse_sensors(data["sensors"]) if "sensors" in data else None,
        actuator=parse_actuator(data.get("actuator", {})),
        stops=parse_stops(data["stops"]) if "stops" in data else None,
        buildable=buildable,
        robustness=parse_robustness(data.get("robustness")),
        lqg=parse_lqg_structure(data.get("lqg")),
    )
