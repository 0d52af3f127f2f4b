"""ISO 8608 random road: spectra, roughness classes, shaping filter and profile generation.

The standard's displacement PSD is ``Gd(n) = Gd(n0) (n / n0)^-2`` with ``n0 = 0.1`` cycle/m
(ISO 8608:2016, Eq. (4) with ``w = 2``). For the analytic evaluation the ``n^-2`` law is given a
lower cut-off ``n00``, ``Gd(n) = Gd(n0) n0^2 / (n^2 + n00^2)``, which at speed V is the output of
the first-order shaping filter ``y' = -2 pi n00 V y + xi`` driven by white noise ``xi``
(docs/paper-notes.md §6). The rear wheel sees the front wheel's profile delayed by
``(b1 + b2) / V`` (§7).

Two roughness tables are kept apart (docs/paper-notes.md §5): :data:`ISO8608_CLASSES`, the
standard's ``Gd(n0)`` at ``n0 = 0.1`` cycle/m, and :data:`PAPER_TABLE1_CLASSES`, the paper's
Table 1, whose values are the standard's divided by four.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from halfcar_tune.errors import ParameterError
from halfcar_tune.model._params import param, validate

__all__ = [
    "ISO8608_CLASSES",
    "PAPER_TABLE1_CLASSES",
    "RoadParams",
    "RoadProfile",
    "RoughnessClass",
    "generate_profile",
    "iso8608_psd",
    "resample_profile",
]


@dataclass(frozen=True, slots=True)
class RoughnessClass:
    """One road class: ``Gd(n0)`` bounds and geometric mean [m^3] at ``n0 = 0.1`` cycle/m."""

    name: str
    lower: float
    mean: float
    upper: float


def _classes(means_1e6: dict[str, float]) -> dict[str, RoughnessClass]:
    return {
        k: RoughnessClass(k, (0.0 if k == "A" else v / 2) * 1e-6, v * 1e-6, v * 2e-6)
        for k, v in means_1e6.items()
    }


ISO8608_CLASSES: dict[str, RoughnessClass] = _classes(
    {"A": 16, "B": 64, "C": 256, "D": 1024, "E": 4096, "F": 16384, "G": 65536, "H": 262144}
)
"""ISO 8608 degree of roughness ``Gd(n0)``, n0-form (``n0 = 0.1`` cycle/m) [m^3]."""

PAPER_TABLE1_CLASSES: dict[str, RoughnessClass] = _classes(
    {"A": 4, "B": 16, "C": 64, "D": 256, "E": 1024, "F": 4096, "G": 16384, "H": 65536}
)
"""The paper's Table 1 (its "S(Omega)" column) [m^3]: the ISO n0-form values divided by 4."""


def iso8608_psd(n: ArrayLike, gd_n0: float, *, n0: float = 0.1) -> NDArray[np.float64]:
    """ISO 8608 one-sided displacement PSD ``Gd(n) = Gd(n0) (n / n0)^-2``.

    Parameters
    ----------
    n : array_like
        Spatial frequency [cycle/m], positive.
    gd_n0 : float
        Degree of roughness ``Gd(n0)`` [m^3].
    n0 : float
        Reference spatial frequency [cycle/m].

    Returns
    -------
    ndarray
        PSD [m^3] (m^2 per cycle/m).
    """
    n = np.asarray(n, dtype=float)
    return gd_n0 * (n / n0) ** -2


@dataclass(frozen=True, slots=True)
class RoadParams:
    """A stationary random road at constant speed, SI units.

    The one-sided spatial PSD is ``Gd(n) = gd_n0 n0^2 / (n^2 + n00^2)``.
    """

    speed: float = param(20.0, unit="m/s", doc="vehicle speed V")
    gd_n0: float = param(256e-6, unit="m^3", doc="degree of roughness Gd(n0)")
    n0: float = param(0.1, unit="cycle/m", doc="reference spatial frequency")
    n00: float = param(0.0279, unit="cycle/m", doc="lower cut-off of the shaping filter")

    def __post_init__(self) -> None:
        validate(self)

    def spatial_psd(self, n: ArrayLike) -> NDArray[np.float64]:
        """One-sided spatial PSD [m^3] at spatial frequency ``n`` [cycle/m]."""
        n = np.asarray(n, dtype=float)
        return self.gd_n0 * self.n0**2 / (n**2 + self.n00**2)

    def sampled_psd(self, n: ArrayLike, spacing: float) -> NDArray[np.float64]:
        """One-sided PSD [m^3] of the profile sampled every ``spacing`` metres, at ``n``
        [cycle/m] up to the Nyquist frequency ``1 / (2 spacing)``.

        The samples (the AR(1) sequence of :func:`generate_profile`, ``spacing = V dt``) are
        exact in distribution, so their spectrum is the continuous one folded about the
        Nyquist frequency, ``sum_k Gd(|n + k / spacing|)``, in closed form

        .. math:: G_s(n) = \\frac{2 \\sigma^2 (1 - \\phi^2) \\Delta}
                  {|1 - \\phi e^{-j 2 \\pi n \\Delta}|^2},
                  \\quad \\phi = e^{-2 \\pi n_{00} \\Delta}.

        Where ``n >> n00`` the ratio to ``Gd(n)`` depends only on ``n`` over the Nyquist
        frequency: ``sum_k (n / (n + k / spacing))^2``, 1.03 at a fifth of it, 1.14 at 0.4
        and ``pi^2 / 4 = 2.47`` at it. (With ``spacing = 0.2`` m, the report's road before it
        sampled at the simulations' step, 0.4 of the Nyquist frequency is 1 cycle/m.)
        """
        n = np.asarray(n, dtype=float)
        if not spacing > 0:
            raise ParameterError(f"spacing must be positive, got {spacing!r}")
        phi = math.exp(-2 * math.pi * self.n00 * spacing)
        z = np.exp(-2j * math.pi * n * spacing)
        return 2 * self.variance * (1 - phi**2) * spacing / np.abs(1 - phi * z) ** 2

    def temporal_psd(self, f: ArrayLike) -> NDArray[np.float64]:
        """One-sided PSD of the road height seen by a wheel [m^2/Hz] at frequency ``f`` [Hz]."""
        f = np.asarray(f, dtype=float)
        return self.spatial_psd(f / self.speed) / self.speed

    @property
    def variance(self) -> float:
        """Profile variance ``pi Gd(n0) n0^2 / (2 n00)`` [m^2]."""
        return math.pi * self.gd_n0 * self.n0**2 / (2 * self.n00)

    @property
    def std(self) -> float:
        """Profile standard deviation [m]."""
        return math.sqrt(self.variance)

    @property
    def pole(self) -> float:
        """Shaping-filter pole ``a = 2 pi n00 V`` [1/s]: ``y' = -a y + xi``."""
        return 2 * math.pi * self.n00 * self.speed

    @property
    def noise_intensity(self) -> float:
        """Intensity ``W`` of the white noise ``xi`` [m^2/s]: ``E[xi(t) xi(s)] = W delta(t-s)``.

        ``W = 2 pi^2 Gd(n0) n0^2 V``, so that ``variance = W / (2 a)``.
        """
        return 2 * math.pi**2 * self.gd_n0 * self.n0**2 * self.speed

    def delay(self, wheelbase: float) -> float:
        """Time [s] for the rear wheel to reach the front wheel's position."""
        return wheelbase / self.speed

    def roughness_class(self, table: dict[str, RoughnessClass] = ISO8608_CLASSES) -> str:
        """The letter of the class in ``table`` whose range holds ``gd_n0``."""
        for name, c in table.items():
            if c.lower <= self.gd_n0 < c.upper:
                return name
        return list(table)[-1]


@dataclass(frozen=True)
class RoadProfile:
    """Road heights seen by the two wheels on a uniform time grid."""

    t: NDArray[np.float64]
    """Time [s]."""
    y1: NDArray[np.float64]
    """Front-wheel road height [m]."""
    y2: NDArray[np.float64]
    """Rear-wheel road height [m], ``y1`` delayed by ``delay_steps`` samples."""
    dt: float
    """Time step [s]."""
    delay_steps: int
    """Rear-wheel delay in samples; ``delay_steps * dt = wheelbase / V`` exactly."""
    speed: float
    """Vehicle speed [m/s]."""

    @property
    def distance(self) -> NDArray[np.float64]:
        """Distance travelled [m]."""
        return self.t * self.speed


def time_step_for_delay(delay: float, dt_target: float) -> tuple[float, int]:
    """Largest time step not above ``dt_target`` that divides ``delay`` exactly.

    Returns
    -------
    dt : float
        Time step [s].
    steps : int
        ``delay / dt``, a whole number.
    """
    if dt_target <= 0 or not math.isfinite(dt_target):
        raise ParameterError(f"dt must be positive and finite, got {dt_target!r}")
    steps = max(1, math.ceil(delay / dt_target - 1e-9))
    return delay / steps, steps


def generate_profile(
    road: RoadParams,
    *,
    wheelbase: float,
    duration: float,
    dt: float,
    rng: np.random.Generator,
) -> RoadProfile:
    """Sample the shaped road at both wheels, exactly in distribution.

    The front-wheel height is the shaping filter's output sampled without discretisation
    error: an AR(1) sequence ``y[k+1] = phi y[k] + s e[k]`` with ``phi = exp(-a dt)``,
    ``s^2 = sigma^2 (1 - phi^2)``, started from the stationary distribution. The time step is
    adjusted down so that the wheelbase delay is a whole number of steps, and the rear wheel
    sees exactly the front wheel's samples delayed.

    Parameters
    ----------
    road : RoadParams
        Road spectrum and speed.
    wheelbase : float
        Distance between axles [m].
    duration : float
        Length of the record [s].
    dt : float
        Largest acceptable time step [s].
    rng : numpy.random.Generator
        Source of randomness.
    """
    if duration <= 0 or not math.isfinite(duration):
        raise ParameterError(f"duration must be positive and finite, got {duration!r}")
    step, delay_steps = time_step_for_delay(road.delay(wheelbase), dt)
    n = math.ceil(duration / step) + 1
    phi = math.exp(-road.pole * step)
    s = road.std * math.sqrt(1.0 - phi * phi)
    from scipy.signal import lfilter

    e = rng.standard_normal(n + delay_steps) * s
    e[0] = road.std * rng.standard_normal()
    y = lfilter([1.0], [1.0, -phi], e)
    y1 = y[delay_steps:]
    y2 = y[: n]
    return RoadProfile(
        t=np.arange(n, dtype=float) * step, y1=y1, y2=y2, dt=step, delay_steps=delay_steps,
        speed=road.speed,
    )


def resample_profile(profile: RoadProfile, dt: float) -> RoadProfile:
    """``profile`` on the uniform grid of step ``dt`` [s] over the same time span, both wheels
    interpolated linearly (the simulators take a road linear between its samples; resample
    a finer profile onto a coarser grid, such as one that divides a controller's sample
    time). The rear wheel's delay is then no longer whole steps: ``delay_steps`` is the
    nearest whole number.

    Raises
    ------
    ParameterError
        ``dt`` is not a positive finite time.
    """
    if not (dt > 0 and math.isfinite(dt)):
        raise ParameterError(f"dt must be positive and finite, got {dt!r}")
    n = math.floor((profile.t[-1] - profile.t[0]) / dt + 1e-9) + 1
    t = profile.t[0] + np.arange(n, dtype=float) * dt
    delay = profile.delay_steps * profile.dt
    return RoadProfile(t=t, y1=np.interp(t, profile.t, profile.y1),
                       y2=np.interp(t, profile.t, profile.y2), dt=float(dt),
                       delay_steps=round(delay / dt), speed=profile.speed)
