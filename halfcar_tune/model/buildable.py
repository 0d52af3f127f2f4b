"""What keeps a design buildable: the limits beyond Table 3 that a car's engineer sets.

The paper's Table 3 limits the 90 % bounds of ten responses. A design can meet all of them
and still fail on a car: a mode with almost no damping rings after every bump, an actuator
whose force x90 sits at its maximum saturates a tenth of the time (and a high-gain loop
that saturates falls into a limit cycle), a gain of 5e7 N/m turns sensor noise into kN, and
feedback of absolute heights holds a steady force after the road steps up. Each limit here
is off unless the scenario sets it; the bundled ``paper`` scenario sets them all
(docs/buildable.md gives the values and why).

In a scenario file the x90 limits on suspension travel and tyre deflection are keys of
``[limits]`` (``travel1, travel2, tyre1, tyre2``, metres) and the others a ``[buildable]``
table::

    [buildable]
    min_damping = 0.05              # least damping ratio of every closed-loop mode [-]
    saturation_probability = 0.01   # largest P(|f| > max_force) of each actuator [-]
    step_height = 0.05              # road step under both wheels [m] ...
                                    # ... whose steady force must stay within max_force
    noise_force = 150.0             # largest force std from sensor noise [N]
    position_noise = 1e-4           # std of the noise on each displacement state [m or rad]
    rate_noise = 1e-3               # std of the noise on each rate state [m/s or rad/s]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from halfcar_tune.errors import ParameterError

__all__ = ["RESPONSE_LIMIT_KEYS", "Buildable", "parse_buildable"]

RESPONSE_LIMIT_KEYS: tuple[str, ...] = ("travel1", "travel2", "tyre1", "tyre2")
"""The ``[limits]`` keys beyond Table 3: x90 limits on suspension travel and tyre
deflection [m] (responses of :data:`~halfcar_tune.model.responses.VARIABLES`)."""

_UNITS = {"min_damping": "-", "saturation_probability": "-", "step_height": "m",
          "noise_force": "N", "position_noise": "m", "rate_noise": "m/s",
          "travel1": "m", "travel2": "m", "tyre1": "m", "tyre2": "m"}


@dataclass(frozen=True, slots=True)
class Buildable:
    """Limits beyond Table 3 (each None: off). SI units."""

    travel1: float | None = None
    """x90 limit of the front suspension travel [m]."""
    travel2: float | None = None
    """x90 limit of the rear suspension travel [m]."""
    tyre1: float | None = None
    """x90 limit of the front tyre deflection [m]."""
    tyre2: float | None = None
    """x90 limit of the rear tyre deflection [m]."""
    min_damping: float | None = None
    """Least damping ratio of every mode of the closed-loop plant ``A - B K`` [-], in (0, 1)."""
    saturation_probability: float | None = None
    """Largest probability that an actuator's force exceeds its ``max_force`` [-], in (0, 1),
    from the Gaussian force of the covariance: ``2 (1 - Phi(max_force / sigma))``."""
    step_height: float | None = None
    """Height of a road step under both wheels [m] after which the steady commanded force of
    each actuator must stay within its ``max_force``."""
    noise_force: float | None = None
    """Largest standard deviation of an actuator's force from sensor noise alone [N]: white
    noise of ``position_noise`` on every displacement and ``rate_noise`` on every rate
    state, through the gain."""
    position_noise: float = 1e-4
    """Standard deviation of the noise on each displacement state [m, rad]."""
    rate_noise: float = 1e-3
    """Standard deviation of the noise on each rate state [m/s, rad/s]."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            unit = "" if _UNITS[f.name] == "-" else f" {_UNITS[f.name]}"
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(f"{f.name} must be a number{unit}, got {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"{f.name} must be positive and finite, got {value!r}{unit}")
            if f.name in ("min_damping", "saturation_probability") and not value < 1:
                raise ParameterError(f"{f.name} must be below 1, got {value!r}")

    @property
    def response_limits(self) -> tuple[tuple[str, float], ...]:
        """``(response, x90 limit [m])`` of the travel and tyre limits that are set."""
        return tuple((k, float(v)) for k in RESPONSE_LIMIT_KEYS
                     if (v := getattr(self, k)) is not None)

    @property
    def any(self) -> bool:
        """Whether any limit is set."""
        return any(getattr(self, f.name) is not None for f in fields(self)
                   if f.name not in ("position_noise", "rate_noise"))

    def as_dict(self) -> dict[str, float | None]:
        """Every field by name (the study's identity records them)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def parse_buildable(limits: dict[str, Any], table: Any) -> Buildable:
    """The :class:`Buildable` of a scenario: the travel and tyre keys of its ``[limits]``
    (removed from ``limits``, which keeps the Table 3 keys) and its ``[buildable]`` table.

    Raises
    ------
    ParameterError
        An unknown key or a bad value, naming it (``buildable.min_damping must be ...``).
    """
    values: dict[str, Any] = {k: limits.pop(k) for k in RESPONSE_LIMIT_KEYS if k in limits}
    if table is not None:
        if not isinstance(table, dict):
            raise ParameterError(f"buildable must be a table (got {table!r})")
        known = [f.name for f in fields(Buildable) if f.name not in RESPONSE_LIMIT_KEYS]
        unknown = sorted(set(table) - set(known))
        if unknown:
            raise ParameterError(f"unknown key buildable.{unknown[0]} (known: "
                                 f"{', '.join(known)})")
        values.update(table)
    try:
        return Buildable(**values)
    except ParameterError as exc:
        where = "limits" if str(exc).split(" ", 1)[0] in RESPONSE_LIMIT_KEYS else "buildable"
        raise ParameterError(f"{where}.{exc}") from None
