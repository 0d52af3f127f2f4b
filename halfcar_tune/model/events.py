"""Discrete road events: a half-sine bump, a pothole, a step and a ramp.

Each event is a height profile ``h(s)`` over the distance ``s`` [m] from its start, on an
otherwise flat road; the car meets it at constant speed, the front wheel first and the rear
wheel the wheelbase later (``(b1 + b2) / V`` seconds).

=========  ======================================  ==============  ==============
kind       profile                                 height default  length default
=========  ======================================  ==============  ==============
bump       ``h sin(pi s / L)`` for ``0 <= s <= L``  0.05 m          0.5 m
pothole    ``-h sin(pi s / L)`` for ``0 <= s <= L`` 0.05 m (depth)  0.5 m
step       ``h`` for ``s >= 0`` (``L = 0``: sharp;  0.05 m          0 m
           else a linear rise over ``L``)
ramp       ``h s / L`` for ``0 <= s <= L``, then    0.05 m          2 m
           ``h``
=========  ======================================  ==============  ==============

The speed defaults to the scenario's road speed. The heights are sampled on the simulation's
time grid and taken linear between samples (a sharp step rises within one time step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.errors import ParameterError
from halfcar_tune.model.road import RoadProfile, time_step_for_delay

__all__ = ["EVENT_DEFAULTS", "EVENT_KINDS", "MAX_EVENT_HEIGHT", "MAX_EVENT_LENGTH",
           "SPEED_RANGE", "RoadEvent", "event_profile"]

EVENT_KINDS: tuple[str, ...] = ("bump", "pothole", "step", "ramp")
"""The kinds of road event."""

EVENT_DEFAULTS: dict[str, tuple[float, float]] = {
    "bump": (0.05, 0.5), "pothole": (0.05, 0.5), "step": (0.05, 0.0), "ramp": (0.05, 2.0),
}
"""Default ``(height [m], length [m])`` of each kind."""

MAX_EVENT_HEIGHT = 0.5
"""The tallest event (the deepest pothole) accepted [m]: a kerb is about 0.15 m, and 0.5 m is
six times the bundled scenarios' suspension travel; a 10 m step was simulated as if a car
could drive over it, and 1e300 m diverged at once."""
MAX_EVENT_LENGTH = 100.0
"""The longest event accepted [m] (a ramp of 100 m is a hill, not an event); its simulation
lasts ``(length + wheelbase) / speed`` s more (1e300 m could not be simulated)."""
SPEED_RANGE = (1.0, 100.0)
"""Speeds accepted over an event [m/s]: from walking pace to 360 km/h (at 1e-6 m/s the
event's simulation ran out of memory, at 1e300 m/s its time step was zero)."""


@dataclass(frozen=True, slots=True)
class RoadEvent:
    """One road event, SI units.

    Parameters
    ----------
    kind : {"bump", "pothole", "step", "ramp"}
        The profile.
    height : float or None
        Height of the bump, step or ramp, depth of the pothole [m] (positive, at most
        :data:`MAX_EVENT_HEIGHT`); None: the kind's default (:data:`EVENT_DEFAULTS`).
    length : float or None
        Length along the road [m] (positive for bump, pothole and ramp; zero or positive
        for the step; at most :data:`MAX_EVENT_LENGTH`); None: the kind's default.
    speed : float or None
        Vehicle speed [m/s], within :data:`SPEED_RANGE`; None: the scenario's road speed.
    """

    kind: str
    height: float | None = None
    length: float | None = None
    speed: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise ParameterError(f"event: unknown kind {self.kind!r} (known: "
                                 f"{', '.join(EVENT_KINDS)})")
        for name, unit in (("height", "m"), ("length", "m"), ("speed", "m/s")):
            v = getattr(self, name)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ParameterError(f"event {self.kind}: {name} must be a finite number in "
                                     f"{unit}, got {v!r}")
            zero_ok = name == "length" and self.kind == "step"
            if v < 0 or (v == 0 and not zero_ok):
                need = "non-negative" if zero_ok else "positive"
                raise ParameterError(f"event {self.kind}: {name} must be {need}, got {v!r} "
                                     f"{unit}")
            most = {"height": MAX_EVENT_HEIGHT, "length": MAX_EVENT_LENGTH}.get(name)
            if most is not None and v > most:
                raise ParameterError(f"event {self.kind}: {name} must be at most {most:g} m, "
                                     f"got {v!r} m")
            lo, hi = SPEED_RANGE
            if name == "speed" and not lo <= v <= hi:
                raise ParameterError(f"event {self.kind}: speed must be from {lo:g} to {hi:g} "
                                     f"m/s, got {v!r} m/s")

    @property
    def resolved_height(self) -> float:
        """Height [m], the default filled in."""
        return EVENT_DEFAULTS[self.kind][0] if self.height is None else float(self.height)

    @property
    def resolved_length(self) -> float:
        """Length [m], the default filled in."""
        return EVENT_DEFAULTS[self.kind][1] if self.length is None else float(self.length)

    def heights(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Road height [m] at distances ``s`` [m] from the event's start."""
        h, L = self.resolved_height, self.resolved_length
        s = np.asarray(s, dtype=float)
        if self.kind in ("bump", "pothole"):
            sign = 1.0 if self.kind == "bump" else -1.0
            inside = (s >= 0) & (s <= L)
            return np.where(inside, sign * h * np.sin(np.pi * np.clip(s, 0, L) / L), 0.0)
        if L == 0.0:  # a sharp step
            return np.where(s >= 0, h, 0.0)
        return h * np.clip(s / L, 0.0, 1.0)

    def label(self) -> str:
        """``bump 0.05 m x 0.5 m`` (kind, height, length)."""
        return f"{self.kind} {self.resolved_height:g} m x {self.resolved_length:g} m"


def event_profile(event: RoadEvent, *, wheelbase: float, speed: float, dt: float,
                  lead: float = 0.5, tail: float = 10.0) -> RoadProfile:
    """The road heights at both wheels as the car drives over ``event``.

    Parameters
    ----------
    event : RoadEvent
        The event (its own speed, if set, replaces ``speed``).
    wheelbase : float
        Distance between the axles [m].
    speed : float
        Vehicle speed [m/s] when the event sets none.
    dt : float
        Largest time step [s]; adjusted down so that the wheelbase delay is whole steps.
    lead : float
        Time [s] on the flat road before the front wheel reaches the event.
    tail : float
        Time [s] simulated after the rear wheel leaves the event.

    Returns
    -------
    RoadProfile
        ``y1`` the front wheel's road height, ``y2`` the same delayed by the wheelbase.
    """
    v = float(event.speed) if event.speed is not None else float(speed)
    if not (v > 0 and math.isfinite(v)):
        raise ParameterError(f"event {event.kind}: speed must be positive, got {v!r} m/s")
    step, delay_steps = time_step_for_delay(wheelbase / v, dt)
    duration = lead + (event.resolved_length + wheelbase) / v + tail
    n = math.ceil(duration / step) + 1
    t = np.arange(n, dtype=float) * step
    y1 = event.heights(v * (t - lead))
    y2 = np.concatenate([np.zeros(delay_steps), y1[: n - delay_steps]])
    return RoadProfile(t=t, y1=y1, y2=y2, dt=step, delay_steps=delay_steps, speed=v)
