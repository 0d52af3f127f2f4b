"""The sensors a controller can read: a catalogue with units, and a scenario's ``[sensors]``.

Every sensor of :data:`SENSORS` is a linear combination of the half-car's generalised
coordinates ``q = [x, theta, xp1, xp2, xt1, xt2]`` (:data:`~halfcar_tune.model.vehicle.
COORDINATES`), of their rates or of their accelerations, with coefficients from the geometry
(:func:`sensor_coefficients`):

=============  ==============  ===========================================  ===============
name           quantity        measures                                     noise density
=============  ==============  ===========================================  ===============
``travel1``    displacement    ``(x + b1 theta) - xt1``, front travel [m]    m/sqrt(Hz)
``travel2``    displacement    ``(x - b2 theta) - xt2``, rear travel [m]     m/sqrt(Hz)
``body_acc1``  acceleration    ``x'' + b1 theta''``, body above the front    (m/s^2)/sqrt(Hz)
                               axle [m/s^2]
``body_acc2``  acceleration    ``x'' - b2 theta''``, body above the rear     (m/s^2)/sqrt(Hz)
                               axle [m/s^2]
``seat_acc1``  acceleration    ``xp1''``, driver seat [m/s^2]                (m/s^2)/sqrt(Hz)
``seat_acc2``  acceleration    ``xp2''``, rear seat [m/s^2]                  (m/s^2)/sqrt(Hz)
``axle_acc1``  acceleration    ``xt1''``, front axle [m/s^2]                 (m/s^2)/sqrt(Hz)
``axle_acc2``  acceleration    ``xt2''``, rear axle [m/s^2]                  (m/s^2)/sqrt(Hz)
``pitch_rate`` velocity        ``theta'``, body pitch rate [rad/s]           (rad/s)/sqrt(Hz)
=============  ==============  ===========================================  ===============

The travels are relative (what a ride-height sensor reads), the accelerations absolute
(what an accelerometer reads, gravity removed), the pitch rate absolute (a gyro). A sensor's
noise is white with the one-sided density ``d > 0`` given, band-limited by an ideal anti-alias
filter at the Nyquist frequency ``fs / 2``, so that a sample has variance ``d^2 fs / 2``.

A scenario's ``[sensors]`` block (:func:`parse_sensors`)::

    [sensors]
    sample_rate = 500        # Hz
    delay_samples = 1        # whole samples of computation delay, >= 0
    [sensors.noise]          # one-sided noise density per sensor, SI unit / sqrt(Hz)
    travel1 = 5e-6           # m/sqrt(Hz)
    body_acc1 = 1.96e-3      # (m/s^2)/sqrt(Hz)
    pitch_rate = 3.5e-4      # (rad/s)/sqrt(Hz)

The measurement vector is in the order of ``[sensors.noise]``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from halfcar_tune.errors import ParameterError
from halfcar_tune.model.vehicle import VehicleParams

__all__ = ["MAX_DELAY_SAMPLES", "SENSORS", "Sensor", "SensorSet", "parse_sensors",
           "sensor_coefficients"]

Quantity = Literal["displacement", "velocity", "acceleration"]


@dataclass(frozen=True)
class Sensor:
    """One entry of the catalogue."""

    name: str
    quantity: Quantity
    """Which derivative of ``q`` it reads: ``displacement`` (q), ``velocity`` (q') or
    ``acceleration`` (q'')."""
    unit: str
    """SI unit of the measurement."""
    density_unit: str
    """Unit of its noise density."""
    description: str


SENSORS: dict[str, Sensor] = {s.name: s for s in (
    Sensor("travel1", "displacement", "m", "m/sqrt(Hz)",
           "front suspension travel (x + b1 theta) - xt1 (relative)"),
    Sensor("travel2", "displacement", "m", "m/sqrt(Hz)",
           "rear suspension travel (x - b2 theta) - xt2 (relative)"),
    Sensor("body_acc1", "acceleration", "m/s^2", "(m/s^2)/sqrt(Hz)",
           "vertical acceleration of the body above the front axle, x'' + b1 theta''"),
    Sensor("body_acc2", "acceleration", "m/s^2", "(m/s^2)/sqrt(Hz)",
           "vertical acceleration of the body above the rear axle, x'' - b2 theta''"),
    Sensor("seat_acc1", "acceleration", "m/s^2", "(m/s^2)/sqrt(Hz)",
           "driver seat vertical acceleration xp1''"),
    Sensor("seat_acc2", "acceleration", "m/s^2", "(m/s^2)/sqrt(Hz)",
           "rear seat vertical acceleration xp2''"),
    Sensor("axle_acc1", "acceleration", "m/s^2", "(m/s^2)/sqrt(Hz)",
           "front axle vertical acceleration xt1''"),
    Sensor("axle_acc2", "acceleration", "m/s^2", "(m/s^2)/sqrt(Hz)",
           "rear axle vertical acceleration xt2''"),
    Sensor("pitch_rate", "velocity", "rad/s", "(rad/s)/sqrt(Hz)", "body pitch rate theta'"),
)}
"""The sensor catalogue by name."""

_COEFFICIENTS: dict[str, Callable[[VehicleParams], tuple[float, ...]]] = {
    "travel1": lambda p: (1.0, p.b1, 0.0, 0.0, -1.0, 0.0),
    "travel2": lambda p: (1.0, -p.b2, 0.0, 0.0, 0.0, -1.0),
    "body_acc1": lambda p: (1.0, p.b1, 0.0, 0.0, 0.0, 0.0),
    "body_acc2": lambda p: (1.0, -p.b2, 0.0, 0.0, 0.0, 0.0),
    "seat_acc1": lambda p: (0.0, 0.0, 1.0, 0.0, 0.0, 0.0),
    "seat_acc2": lambda p: (0.0, 0.0, 0.0, 1.0, 0.0, 0.0),
    "axle_acc1": lambda p: (0.0, 0.0, 0.0, 0.0, 1.0, 0.0),
    "axle_acc2": lambda p: (0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
    "pitch_rate": lambda p: (0.0, 1.0, 0.0, 0.0, 0.0, 0.0),
}


def sensor_coefficients(name: str, params: VehicleParams) -> tuple[float, ...]:
    """The coefficients ``c`` over the coordinates: the sensor reads ``c . q``, ``c . q'`` or
    ``c . q''`` by its :attr:`Sensor.quantity` (lengths in m, so ``b1 theta`` is in m)."""
    if name not in _COEFFICIENTS:
        raise ParameterError(f"unknown sensor {name!r} (known: {', '.join(SENSORS)})")
    return _COEFFICIENTS[name](params)


@dataclass(frozen=True)
class SensorSet:
    """The measurements of a sampled controller: sensors with noise, a rate and a delay.

    Attributes
    ----------
    noise : tuple of (name, density)
        The sensors in measurement order, each with its one-sided noise density [SI unit of
        the sensor / sqrt(Hz)], > 0.
    sample_rate : float
        ``fs`` [Hz], > 0: the controller reads every sensor and updates its command every
        ``1 / fs`` s (zero-order hold).
    delay_samples : int
        Computation delay ``d``, 0 to :data:`MAX_DELAY_SAMPLES` [samples]: the command
        computed from the samples at instant ``k`` acts from instant ``k + d`` (``d = 0``: at once).
    """

    noise: tuple[tuple[str, float], ...]
    sample_rate: float
    delay_samples: int = 0

    def __post_init__(self) -> None:
        if not self.noise:
            raise ParameterError("sensors.noise: name at least one sensor")
        seen: set[str] = set()
        for name, d in self.noise:
            if name not in SENSORS:
                raise ParameterError(f"sensors.noise.{name}: unknown sensor (known: "
                                     f"{', '.join(SENSORS)})")
            if name in seen:
                raise ParameterError(f"sensors.noise.{name}: given twice")
            seen.add(name)
            unit = SENSORS[name].density_unit
            if isinstance(d, bool) or not isinstance(d, int | float) or not math.isfinite(d):
                raise ParameterError(f"sensors.noise.{name} must be a finite number in {unit}, "
                                     f"got {d!r}")
            if d <= 0:
                raise ParameterError(f"sensors.noise.{name} must be positive (a noiseless sensor "
                                     f"makes the Kalman filter singular), got {d!r} {unit}")
        fs = self.sample_rate
        if isinstance(fs, bool) or not isinstance(fs, int | float) or not math.isfinite(fs):
            raise ParameterError(f"sensors.sample_rate must be a finite number in Hz, got {fs!r}")
        if fs <= 0:
            raise ParameterError(f"sensors.sample_rate must be positive, got {fs!r} Hz")
        dl = self.delay_samples
        if isinstance(dl, bool) or not isinstance(dl, int) or not 0 <= dl <= MAX_DELAY_SAMPLES:
            raise ParameterError(f"sensors.delay_samples must be a whole number from 0 to "
                                 f"{MAX_DELAY_SAMPLES} (a computation delay longer than that "
                                 "is a controller too fast for its processor: lower "
                                 f"sensors.sample_rate), got {dl!r}")

    @property
    def names(self) -> tuple[str, ...]:
        """The sensors in measurement order."""
        return tuple(n for n, _ in self.noise)

    @property
    def densities(self) -> tuple[float, ...]:
        """Their one-sided noise densities [SI unit / sqrt(Hz)]."""
        return tuple(float(d) for _, d in self.noise)

    @property
    def units(self) -> tuple[str, ...]:
        """Their SI units."""
        return tuple(SENSORS[n].unit for n in self.names)

    @property
    def sample_time(self) -> float:
        """``T = 1 / fs`` [s]."""
        return 1.0 / float(self.sample_rate)

    def sample_variances(self) -> tuple[float, ...]:
        """Variance of one sample's noise, ``d^2 fs / 2`` [SI unit^2] (anti-alias filter at
        Nyquist)."""
        return tuple(d * d * float(self.sample_rate) / 2.0 for d in self.densities)

    def as_dict(self) -> dict[str, Any]:
        """``{"sample_rate", "delay_samples", "noise": {name: density}}``."""
        return {"sample_rate": float(self.sample_rate), "delay_samples": self.delay_samples,
                "noise": dict(self.noise)}


MAX_DELAY_SAMPLES = 10
"""The longest computation delay accepted [samples]. A controller that needs more than ten
sample periods to compute its command runs faster than its processor can (lower the
``sample_rate``); each sample of delay adds two states to the sampled plant and the LQG
controller, so 1000 took 42 s and wrote 45 MB, and 100000 did not end."""
_KEYS = ("sample_rate", "delay_samples", "noise")


def parse_sensors(table: Mapping[str, Any]) -> SensorSet:
    """A :class:`SensorSet` from a scenario file's ``[sensors]`` table (format in the module
    docstring).

    Raises
    ------
    ParameterError
        An unknown key or sensor, a noise density that is not a positive number, a missing or
        non-positive ``sample_rate``, a ``delay_samples`` that is not a whole number >= 0; the
        message names the field (``sensors.noise.<name>``, ``sensors.sample_rate``, ...).
    """
    if not isinstance(table, Mapping):
        raise ParameterError(f"sensors must be a table (got {table!r})")
    unknown = sorted(set(table) - set(_KEYS))
    if unknown:
        raise ParameterError(f"unknown key sensors.{unknown[0]} (known: {', '.join(_KEYS)})")
    if "sample_rate" not in table:
        raise ParameterError("sensors.sample_rate is missing (the controller's rate in Hz)")
    noise = table.get("noise")
    if not isinstance(noise, Mapping):
        raise ParameterError("sensors.noise must be a table of sensor = noise density "
                             f"(known sensors: {', '.join(SENSORS)})")
    return SensorSet(noise=tuple(noise.items()), sample_rate=table["sample_rate"],
                     delay_samples=table.get("delay_samples", 0))
