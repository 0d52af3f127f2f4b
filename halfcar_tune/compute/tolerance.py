"""A design's loop on the car as built: actuator gains, sensor scale factors, masses, springs
and speed off their nominal values, the controller unchanged.

The controller a car carries is designed once on the nominal model; the car it meets differs
within its tolerances. Each :class:`ModelDraw` is one such car: its own masses and springs
(so its own ``A``), its own speed (so its own road and rear-wheel delay), actuators that
deliver ``gain`` times the force commanded (seen as such by the accelerometers) and, for a
sampled controller, sensors that read ``scale`` times the truth. The draw's loop is the
nominal controller on that car, and its exact linear x90 is the stationary covariance of
that loop (:func:`~halfcar_tune.compute.evaluate.covariance_x90` for a state-feedback gain,
:func:`~halfcar_tune.compute.lqg_statistics.evaluate_lqg` on the whole sampled loop for a
controller), the same computation as a nominal evaluation but on another plant.

:data:`TOLERANCES` are the ranges a design is checked over: actuator gain 0.7-1.4 (each
channel), sensor scale factors +-5 % (each sensor), body and seat masses +-10 %, suspension
springs +-15 %, speed 15-25 m/s. :func:`gain_draws` are the corner cases of the actuator gain
(each channel and both at 0.7 and 1.4), :func:`model_draws` uniform draws over every range.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import VARIABLES, build_augmented
from halfcar_tune.compute.evaluate import Plant, covariance_x90
from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.compute.lqg_statistics import closed_loop, evaluate_lqg
from halfcar_tune.compute.sampled import SampledPlant, sample_plant
from halfcar_tune.errors import EvaluationError, ParameterError
from halfcar_tune.model.scenario import TABLE3_VARIABLES
from halfcar_tune.model.vehicle import build_half_car

__all__ = [
    "TOLERANCES",
    "DrawResult",
    "ModelDraw",
    "ToleranceCheck",
    "Tolerances",
    "check_tolerances",
    "draw_plant",
    "gain_draws",
    "model_draws",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Tolerances:
    """The ranges a car may differ from its nominal model within (``[low, high]`` factors of
    the nominal value [-], the speed in m/s)."""

    actuator_gain: tuple[float, float] = (0.7, 1.4)
    sensor_scale: tuple[float, float] = (0.95, 1.05)
    masses: tuple[float, float] = (0.9, 1.1)
    """Of the body mass and pitch inertia together (``m``, ``I``) and of each seat mass."""
    springs: tuple[float, float] = (0.85, 1.15)
    """Of each suspension spring (``k1``, ``k2``)."""
    speed: tuple[float, float] = (15.0, 25.0)
    """[m/s]."""


TOLERANCES = Tolerances()
"""The tolerances every design is checked over."""

_MASSES = ("m", "m_p1", "m_p2")
_SPRINGS = ("k1", "k2")


@dataclass(frozen=True)
class ModelDraw:
    """One car within the tolerances."""

    name: str
    actuator_gain: tuple[float, float] = (1.0, 1.0)
    """Force delivered per force commanded, front and rear [-]."""
    sensor_scale: tuple[float, ...] = ()
    """Reading per true value of each sensor, in the sensor set's order [-] (empty: 1)."""
    vehicle: tuple[tuple[str, float], ...] = ()
    """Factors on :class:`~halfcar_tune.model.vehicle.VehicleParams` fields [-] (the body
    mass's factor applies to its pitch inertia too)."""
    speed: float | None = None
    """[m/s]; ``None``: the scenario's."""

    def describe(self) -> str:
        """One line: what differs from the nominal car."""
        parts = []
        if self.actuator_gain != (1.0, 1.0):
            parts.append("actuator gain " + " / ".join(f"{g:.3g}" for g in self.actuator_gain))
        parts += [f"{k} x{v:.3f}" for k, v in self.vehicle]
        if self.sensor_scale:
            lo, hi = min(self.sensor_scale), max(self.sensor_scale)
            parts.append(f"sensor scale {lo:.3f}-{hi:.3f}")
        if self.speed is not None:
            parts.append(f"speed {self.speed:.1f} m/s")
        return ", ".join(parts) or "nominal"


def gain_draws(tol: Tolerances = TOLERANCES) -> tuple[ModelDraw, ...]:
    """The actuator gain's corners: each channel alone and both, at the low and high gain."""
    out = []
    for g in tol.actuator_gain:
        out += [ModelDraw(f"both x{g:g}", (g, g)), ModelDraw(f"f1 x{g:g}", (g, 1.0)),
                ModelDraw(f"f2 x{g:g}", (1.0, g))]
    return tuple(out)


def model_draws(rng: np.random.Generator, n: int, n_sensors: int = 0,
                tol: Tolerances = TOLERANCES) -> tuple[ModelDraw, ...]:
    """``n`` cars drawn uniformly over every range of ``tol`` (``n_sensors`` scale factors
    each, for a sampled controller's sensor set)."""
    if not (isinstance(n, int) and 1 <= n <= 10_000):
        raise ParameterError(f"the number of model draws must be 1-10000, got {n!r}")
    out = []
    for i in range(n):
        gain = tuple(float(v) for v in rng.uniform(*tol.actuator_gain, size=2))
        vehicle = tuple((k, float(rng.uniform(*tol.masses))) for k in _MASSES)
        vehicle += tuple((k, float(rng.uniform(*tol.springs))) for k in _SPRINGS)
        scale = tuple(float(v) for v in rng.uniform(*tol.sensor_scale, size=n_sensors))
        out.append(ModelDraw(f"draw {i + 1}", (gain[0], gain[1]), scale, vehicle,
                             float(rng.uniform(*tol.speed))))
    return tuple(out)


def draw_plant(nominal: Plant, draw: ModelDraw) -> Plant:
    """The continuous plant of ``draw``: the nominal calibrated vehicle and road with the
    draw's masses, springs and speed, its actuators delivering ``actuator_gain`` times the
    command (``B`` scaled: the force outputs ``f1``, ``f2`` stay the command)."""
    s = nominal.scenario
    p = s.vehicle
    changes = {k: getattr(p, k) * f for k, f in draw.vehicle}
    if "m" in changes:
        changes["I_p"] = p.I_p * changes["m"] / p.m
    vehicle = replace(p, **changes)
    road = s.road if draw.speed is None else replace(s.road, speed=draw.speed)
    car = build_half_car(vehicle)
    G = np.diag(np.asarray(draw.actuator_gain, dtype=float))
    car = replace(car, Bq=car.Bq @ G, B=car.B @ G)
    delay = nominal.aug.blocks["delay"]
    aug = build_augmented(car, road, pade_order=delay.stop - delay.start)
    scenario = replace(s, name=f"{s.name}:{draw.name}", vehicle=vehicle, road=road,
                       calibration=None, conditions=None)
    return Plant(scenario, car, aug, None)


@dataclass(frozen=True)
class DrawResult:
    """The nominal controller on one car within the tolerances."""

    draw: ModelDraw
    stable: bool
    decay: float
    """Decay rate of the slowest mode [1/s] (negative: growing)."""
    x90: dict[str, float]
    """Exact linear x90 of the Table 3 variables (NaN when unstable)."""
    ratio: float
    """Largest x90 over its Table 3 limit [-] (inf when unstable)."""
    limits: dict[str, float] = field(default_factory=dict)
    """The Table 3 limits judged against [SI units]."""

    @property
    def passes(self) -> bool:
        """Stable, every Table 3 x90 within its limit."""
        return self.stable and self.ratio <= 1.0


@dataclass(frozen=True)
class ToleranceCheck:
    """Every car checked: the actuator-gain corners and the model draws."""

    results: tuple[DrawResult, ...]
    scheduled: bool = False
    """The sampled controller was scheduled on each car's speed (the controller of its table
    speed, :mod:`halfcar_tune.model.schedule`)."""

    @property
    def passed(self) -> int:
        """How many cars the design passes on."""
        return sum(r.passes for r in self.results)

    @property
    def worst(self) -> DrawResult:
        """The car of the largest ratio to a limit (an unstable one first)."""
        return max(self.results, key=lambda r: (not r.stable, r.ratio))

    @property
    def failures(self) -> tuple[DrawResult, ...]:
        """The cars the design fails on (unstable, or a Table 3 x90 above its limit)."""
        return tuple(r for r in self.results if not r.passes)

    def reasons(self, most: int = 5) -> tuple[str, ...]:
        """One sentence per failing car (the first ``most``, then how many more)."""
        out = []
        for r in self.failures[:most]:
            if not r.stable:
                out.append(f"tolerances: unstable on the car with {r.draw.describe()} "
                           f"(slowest mode decay {r.decay:.3g} 1/s)")
            else:
                worst = max(r.x90, key=lambda v: r.x90[v] / r.limits[v])
                out.append(f"tolerances: on the car with {r.draw.describe()}, {worst} x90 is "
                           f"{r.ratio:.3g} x its limit")
        if len(self.failures) > most:
            out.append(f"tolerances: and {len(self.failures) - most} more cars fail")
        return tuple(out)

    def summary(self) -> str:
        """One line: how many cars pass, and the worst."""
        w = self.worst
        worst = (f"unstable on {w.draw.describe()}" if not w.stable else
                 f"worst {w.ratio:.3g} x a limit ({w.draw.describe()}), slowest decay "
                 f"{min(r.decay for r in self.results):.3g} 1/s")
        return f"{self.passed} of {len(self.results)} cars pass; {worst}"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (a value that is not finite is null): each car and its figures."""
        def num(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        from halfcar_tune.model.schedule import SCHEDULE_STEP

        return {"passed": self.passed, "cars": len(self.results),
                "speed_scheduled": self.scheduled,
                "schedule_step_m_s": SCHEDULE_STEP if self.scheduled else None, "results": [
            {"car": r.draw.name, "describe": r.draw.describe(),
             "actuator_gain": list(r.draw.actuator_gain),
             "sensor_scale": list(r.draw.sensor_scale), "vehicle": dict(r.draw.vehicle),
             "speed": r.draw.speed, "stable": r.stable, "decay_per_s": num(r.decay),
             "ratio": num(r.ratio), "passes": r.passes,
             "x90": {k: num(v) for k, v in r.x90.items()}} for r in self.results]}


def _judge(draw: ModelDraw, x90: Array | dict[str, float], limits: dict[str, float],
           decay: float) -> DrawResult:
    if isinstance(x90, dict):
        table = {v: float(x90[v]) for v in TABLE3_VARIABLES}
    else:
        table = {v: float(x90[VARIABLES.index(v)]) for v in TABLE3_VARIABLES}
    ratio = max(table[v] / limits[v] for v in TABLE3_VARIABLES)
    return DrawResult(draw, True, decay, table, ratio if math.isfinite(ratio) else math.inf,
                      dict(limits))


def _unstable(draw: ModelDraw, decay: float, limits: dict[str, float]) -> DrawResult:
    return DrawResult(draw, False, decay, {v: math.nan for v in TABLE3_VARIABLES}, math.inf,
                      dict(limits))


def _state_draw(nominal: Plant, K: Array, draw: ModelDraw, limits: dict[str, float]
                ) -> DrawResult:
    p = draw_plant(nominal, draw)
    n = p.aug.n_plant
    lam = np.linalg.eigvals(p.aug.A[:n, :n] - p.aug.B[:n] @ K)
    decay = float(-lam.real.max())
    if not decay > 0:
        return _unstable(draw, decay, limits)
    try:
        x90 = covariance_x90(p.aug, K)
    except EvaluationError:
        return _unstable(draw, decay, limits)
    return _judge(draw, x90, limits, decay)


Schedule = Callable[[float], LqgController]
"""The sampled controller of the same weights designed for a speed [m/s]: a controller with
a road model is scheduled on the car's speed (every car measures it)."""


def _lqg_draw(nominal_sp: SampledPlant, ctrl: LqgController, draw: ModelDraw,
              limits: dict[str, float], schedule: Schedule | None = None) -> DrawResult:
    base = nominal_sp.plant
    if schedule is not None and draw.speed is not None:
        ctrl = schedule(draw.speed)
    s = base.scenario
    if s.sensors is None:
        raise ParameterError("a sampled controller's tolerances need the scenario's sensors")
    p = draw_plant(base, draw)
    sp = sample_plant(p, s.sensors, actuator_bandwidth=s.actuator.bandwidth, wk=False)
    c = ctrl
    if draw.sensor_scale:
        scale = np.asarray(draw.sensor_scale, dtype=float)
        if scale.size != ctrl.B.shape[1]:
            raise ParameterError(f"{scale.size} sensor scale factors for a controller of "
                                 f"{ctrl.B.shape[1]} inputs")
        c = replace(c, B=c.B * scale[None, :], D=c.D * scale[None, :])
    c = replace(c, plain=False)  # no separation on another plant: the whole loop
    try:
        ev = evaluate_lqg(sp, c)
    except EvaluationError:
        r = float(np.abs(np.linalg.eigvals(closed_loop(sp, c)[0])).max())
        decay = -math.log(r) / sp.sample_time if r > 0 else math.inf
        return _unstable(draw, decay, limits)
    decay = -math.log(ev.spectral_radius) / sp.sample_time
    return _judge(draw, dict(ev.x90), limits, decay)


def check_tolerances(plant: Plant, draws: Sequence[ModelDraw], *, K: Array | None = None,
                     controller: tuple[SampledPlant, LqgController] | None = None,
                     schedule: Schedule | None = None) -> ToleranceCheck:
    """The nominal design on every car of ``draws``: a state-feedback gain ``K`` (2, 12) [N
    per state unit] on the continuous loop (no actuator lag: a scenario with one is refused),
    or a sampled ``controller`` (its nominal sampled plant and itself) on each car's sampled
    loop (its sensors, delay and lag). The Table 3 limits are ``plant``'s scenario's. With
    ``schedule``, a draw at another speed runs ``schedule(speed)`` instead of the controller
    (its filter's road model and rear-wheel delay are that speed's); the other tolerances
    apply to it as they do to the nominal controller.

    Raises
    ------
    ParameterError
        Neither or both of ``K`` and ``controller``, or a state gain on a scenario with an
        actuator lag (its loop is not the continuous one).
    """
    limits = plant.scenario.limits.as_dict()
    if (K is None) == (controller is None):
        raise ParameterError("check_tolerances needs a gain K or a controller, not both")
    if K is not None:
        if plant.scenario.actuator.bandwidth is not None:
            raise ParameterError("the tolerances of a state gain are checked without an "
                                 "actuator lag; this scenario declares one")
        gain = np.asarray(K, dtype=float)
        return ToleranceCheck(tuple(_state_draw(plant, gain, d, limits) for d in draws))
    assert controller is not None
    sp, ctrl = controller
    return ToleranceCheck(tuple(_lqg_draw(sp, ctrl, d, limits, schedule) for d in draws),
                          scheduled=schedule is not None)
