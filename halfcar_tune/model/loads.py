"""Static loads and sensor offsets: what a car meets that a zero-mean road never shows.

A static load is a weight put on the car at rest (a passenger on a seat, luggage over an axle),
a constant generalised force on ``q = [x, theta, xp1, xp2, xt1, xt2]``
(:data:`~halfcar_tune.model.vehicle.COORDINATES`), positive upwards, so a weight is negative.
Its added mass is left out: at steady state no mass matters, only stiffness and the
controller's static gain. A sensor offset is a constant error added to one sensor's reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.errors import ParameterError
from halfcar_tune.model.vehicle import GRAVITY, VehicleParams

__all__ = ["LOAD_CASES", "OFFSET_CASES", "SensorOffset", "StaticLoad"]

Place = Literal["seat1", "seat2", "front_axle", "rear_axle"]


@dataclass(frozen=True)
class StaticLoad:
    """A weight of ``mass`` [kg] at ``place``: a seat (on the seat mass) or over an axle (on
    the body, at ``x + b1 theta`` or ``x - b2 theta``)."""

    name: str
    mass: float
    """[kg]."""
    place: Place

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise ParameterError(f"static load {self.name!r}: mass must be positive, got "
                                 f"{self.mass!r} kg")

    def generalised_force(self, params: VehicleParams) -> NDArray[np.float64]:
        """(6,) the weight as a generalised force over ``q`` [N, N m]."""
        w = -self.mass * GRAVITY
        f = np.zeros(6)
        if self.place == "seat1":
            f[2] = w
        elif self.place == "seat2":
            f[3] = w
        elif self.place == "front_axle":
            f[0], f[1] = w, w * params.b1
        else:
            f[0], f[1] = w, -w * params.b2
        return f


LOAD_CASES: tuple[StaticLoad, ...] = (
    StaticLoad("passenger_seat1", 75.0, "seat1"),
    StaticLoad("passenger_seat2", 75.0, "seat2"),
    StaticLoad("luggage_rear", 100.0, "rear_axle"),
)
"""The static loads every design is checked under: a 75 kg passenger (the paper's occupant,
EU Regulation 1230/2012's standard occupant mass) on each seat in turn, and 100 kg of luggage
over the rear axle (reported, not limited: the passive car's front travel barely moves under
it, so a ratio to it means nothing)."""


@dataclass(frozen=True)
class SensorOffset:
    """A constant error ``value`` [SI unit of the sensor] on every sensor of one quantity."""

    name: str
    quantity: Literal["displacement", "velocity", "acceleration"]
    value: float


OFFSET_CASES: tuple[SensorOffset, ...] = (
    SensorOffset("ride_height_1mm", "displacement", 1e-3),
    SensorOffset("accelerometer_bias", "acceleration", 0.05),
    SensorOffset("gyro_bias", "velocity", math.radians(0.5)),
)
"""A 1 mm ride-height-sensor offset [m], a 0.05 m/s^2 accelerometer bias, a 0.5 deg/s gyro
bias [rad/s]; each applied to each sensor of its quantity in turn."""
