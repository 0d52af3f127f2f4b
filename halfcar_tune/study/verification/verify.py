"""Time-domain verification of a design on the car with its nonlinearities.

:func:`verify_design` simulates a gain (:mod:`halfcar_tune.compute.nonlinear`: actuator
saturation and lag, tyre lift-off, end-stops) on several seeded realisations of the scenario's
random road and on road events (:mod:`halfcar_tune.model.events`), and states whether the
design holds up.

The pass rule
-------------
A design **passes** when

1. no simulation diverged;
2. every Table 3 limit holds with 95 % confidence: ``simulated_x90 + ci <= limit`` for each
   of the ten variables (the upper end of the interval below the limit). A variable whose
   interval holds its limit (``simulated_x90 - ci <= limit < simulated_x90 + ci``) is
   *undecided*: the design does not pass, and more realisations may decide it
   (:attr:`Verification.undecided`). Where the loop stayed linear on every realisation (a
   continuous gain without an actuator lag, and no saturation, lift-off or stop contact), the
   simulation is the linear loop's and each limit is judged on the exact covariance x90
   instead (``linear_x90 <= limit``, :attr:`Verification.linear_loop`). For ``f1, f2`` the
   simulated x90 is that of the *commanded* force ``-K x`` before the clip (with
   ``max_force`` equal to the limit, the command's x90 is above the limit exactly when the
   actuator saturates more than 10 % of the time; the exerted force can never show it);
3. after every road event the forces come to rest: no limit cycle (the exerted force still
   swings by more than :data:`LIMIT_CYCLE_FRACTION` of ``max_force``, half peak-to-peak, over
   the last :data:`FINAL_WINDOW` seconds of the tail) and no steady commanded force above
   ``max_force`` (its mean over that window).

``simulated_x90`` of a response is the 90 % quantile of ``|y|`` after the start-up
transient (the bound ``|y|`` stays below 90 % of the time, Gaussian or not), averaged over the
realisations; ``ci`` is the Student-t 95 % half-width of that mean from the realisations'
spread.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import Plant, covariance_x90
from halfcar_tune.compute.nonlinear import (
    DEFAULT_DT,
    NONLINEAR_OUTPUTS,
    NONLINEAR_UNITS,
    Nonlinearities,
    NonlinearResult,
    hardware_of,
    simulate_nonlinear,
)
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.events import EVENT_KINDS, RoadEvent, event_profile
from halfcar_tune.model.road import RoadProfile, generate_profile, resample_profile
from halfcar_tune.model.scenario import TABLE3_VARIABLES

if TYPE_CHECKING:
    from halfcar_tune.compute.lqg import LqgController
    from halfcar_tune.compute.robustness import GainCase, RobustnessMeasures
    from halfcar_tune.compute.sampled import SampledPlant
    from halfcar_tune.compute.tolerance import ToleranceCheck

__all__ = [
    "DEFAULT_EVENTS",
    "DURATION_RANGE",
    "FINAL_WINDOW",
    "LIMIT_CYCLE_FRACTION",
    "MAX_EVENT_TAIL",
    "MAX_MODEL_DRAWS",
    "MAX_REALISATIONS",
    "MIN_EVENT_TAIL",
    "MODEL_DRAWS",
    "SETTLING_BAND",
    "EventResult",
    "SeatMeasures",
    "Verification",
    "VerifySettings",
    "event_tail_for",
    "verify",
    "verify_controller",
    "verify_design",
]

DEFAULT_EVENTS: tuple[RoadEvent, ...] = tuple(RoadEvent(k) for k in EVENT_KINDS)
"""A bump, a pothole, a step and a ramp with their default sizes, at the scenario's speed."""
DURATION_RANGE = (1.0, 3600.0)
"""Lengths of a random-road realisation accepted [s]: at least a second (the period of the
body's slowest mode; shorter left no sample to take a quantile of, an IndexError), at most an
hour (a realisation is simulated whole, about 0.2 GB a 600 s; 1e9 s ran out of memory)."""
MAX_REALISATIONS = 1000
"""The most road realisations accepted (the confidence half-width shrinks as ``1 / sqrt(n)``:
1000 is a tenth of the default 12's; 100000 would take days)."""
FINAL_WINDOW = 1.0
"""Last part of an event's tail [s] read for its steady state and residual swing."""
LIMIT_CYCLE_FRACTION = 0.05
"""A residual force swing above this fraction of ``max_force`` is a limit cycle."""
SETTLING_BAND = 0.05
"""Settled: every monitored response within this fraction of its peak of its final value."""
_SETTLING_RESPONSES = ("xp1_acc", "xp2_acc", "f1", "f2")
_LINEAR_TOLERANCE = 1e-9
"""Relative slack of the exact linear x90 against its limit (the search's own constraint is
met to rounding)."""
_SEATS = {"xp1": "xp1_acc_wk", "xp2": "xp2_acc_wk"}
MIN_EVENT_TAIL = 10.0
"""Shortest default tail after an event [s]."""
MAX_EVENT_TAIL = 120.0
"""Longest default tail [s]: a loop slower than 24 s is judged on two minutes."""


def event_tail_for(time_constant: float) -> float:
    """The default tail after an event [s]: five of the loop's slowest time constants
    ``time_constant`` [s] (a mode has decayed to 0.7 % of its start), at least
    :data:`MIN_EVENT_TAIL` and at most :data:`MAX_EVENT_TAIL`, plus the final window."""
    if not math.isfinite(time_constant):
        return MAX_EVENT_TAIL
    return min(MAX_EVENT_TAIL, max(MIN_EVENT_TAIL, 5.0 * time_constant + FINAL_WINDOW))


DENSE_POINTS = 21
"""Fractions of each actuator's command, 0 to 1, on the verification's grid of saturated
cases (21 x 21 pairs: steps of 0.05, between the search's steps of 0.25)."""
MODEL_DRAWS = 20
"""Cars drawn within the tolerances by default, beside the six actuator-gain corners."""
MAX_MODEL_DRAWS = 1000


def _with_robustness(v: Verification, plant: Plant, m: RobustnessMeasures,
                     check: ToleranceCheck | None, dense: Sequence[GainCase] = ()
                     ) -> Verification:
    """``v`` with the robustness measures judged against the scenario's ``[robustness]``
    limits and the tolerance check's verdict joined to its own: one verdict, every reason.
    ``dense``: the saturated cases of the finer grid (each must be stable)."""
    from dataclasses import replace

    from halfcar_tune.study.verification.robust_verdict import robustness_reasons

    extra = robustness_reasons(m, plant.scenario.robustness, dense)
    if check is not None:
        extra += check.reasons()
    return replace(v, robustness=m, tolerance=check, passes=v.passes and not extra,
                   reasons=v.reasons + extra)


def _draws(rng: np.random.Generator, n: int | None, n_sensors: int) -> tuple[Any, ...]:
    """The actuator-gain corners and ``n`` seeded model draws (``rng`` is a child of the
    verification's, spawned after the roads: they are unchanged by the check)."""
    from halfcar_tune.compute.tolerance import gain_draws, model_draws

    if n is None:
        return ()
    child = rng.spawn(1)[0]
    return gain_draws() + (model_draws(child, n, n_sensors) if n else ())


@dataclass(frozen=True)
class SeatMeasures:
    """ISO 2631-1 measures of one seat's Wk-weighted vertical acceleration on the random
    road (means over the realisations)."""

    rms: float
    """Weighted r.m.s. acceleration ``a_w`` [m/s^2]."""
    crest_factor: float
    """Peak ``|a_w|`` over ``a_w`` [-] (ISO 2631-1 6.2.1: above 9 the r.m.s. understates)."""
    vdv: float
    """Vibration dose value ``(int a_w^4 dt)^(1/4)`` over one realisation [m/s^1.75]."""

    def to_dict(self) -> dict[str, float]:
        return {"rms": self.rms, "crest_factor": self.crest_factor, "vdv": self.vdv}


@dataclass(frozen=True)
class EventResult:
    """The car's response to one road event."""

    event: RoadEvent
    speed: float
    """Speed over the event [m/s]."""
    peaks: dict[str, float]
    """Largest ``|y|`` of each of :data:`~halfcar_tune.compute.nonlinear.NONLINEAR_OUTPUTS`
    [SI units]."""
    settling_time: float | None
    """Time after the rear wheel leaves the event until the seat accelerations and forces
    stay within :data:`SETTLING_BAND` of their peaks around their final values [s]; None when
    they have not settled by the start of the final window."""
    steady_force: tuple[float, float]
    """Mean commanded force ``-K x`` of each actuator over the final window [N]."""
    residual_swing: tuple[float, float]
    """Half the peak-to-peak exerted force of each actuator over the final window [N]."""
    limit_cycle: bool
    """A residual swing above :data:`LIMIT_CYCLE_FRACTION` of ``max_force`` (also true when the
    simulation diverged)."""
    saturated_fraction: tuple[float, float]
    lift_off_fraction: tuple[float, float]
    stop_hits: tuple[int, int]
    diverged: bool = False
    """The simulation left +-1000 SI units and stopped: the final window's figures
    (``steady_force``, ``residual_swing``) are NaN, JSON ``null``."""

    def to_dict(self) -> dict[str, Any]:
        """Everything as JSON-ready values (``None`` for an unsettled event and for a figure
        a diverged simulation has no value of)."""
        e = self.event
        return _json_safe({
            "kind": e.kind, "height": e.resolved_height, "length": e.resolved_length,
            "speed": self.speed, "peaks": dict(self.peaks), "settling_time": self.settling_time,
            "steady_force": {"f1": self.steady_force[0], "f2": self.steady_force[1]},
            "residual_swing": {"f1": self.residual_swing[0], "f2": self.residual_swing[1]},
            "limit_cycle": self.limit_cycle,
            "saturated_fraction": {"f1": self.saturated_fraction[0],
                                   "f2": self.saturated_fraction[1]},
            "lift_off_fraction": {"tyre1": self.lift_off_fraction[0],
                                  "tyre2": self.lift_off_fraction[1]},
            "stop_hits": {"stop1": self.stop_hits[0], "stop2": self.stop_hits[1]},
            "diverged": self.diverged,
        })


def _json_safe(value: Any) -> Any:
    """``value`` with every NaN or infinite float replaced by None, recursively: JSON (RFC
    8259) has no NaN, and ``json.dumps`` would write a bare ``NaN``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


@dataclass(frozen=True)
class Verification:
    """What the time-domain verification of one design found."""

    design: str
    """A label of the design."""
    linear_x90: dict[str, float]
    """x90 of :data:`~halfcar_tune.compute.augmented.VARIABLES` from the linear covariance."""
    simulated_x90: dict[str, float]
    """Mean 90 % quantile of ``|y|`` of each of
    :data:`~halfcar_tune.compute.nonlinear.NONLINEAR_OUTPUTS` over the realisations."""
    ci: dict[str, float]
    """Student-t 95 % half-width of each ``simulated_x90`` (same units)."""
    saturated_fraction: dict[str, float]
    """Fraction of time each actuator (``f1``, ``f2``) is saturated on the random road."""
    lift_off_fraction: dict[str, float]
    """Fraction of time each tyre (``tyre1``, ``tyre2``) carries no load."""
    stop_hits: dict[str, int]
    """Times each end-stop (``stop1``, ``stop2``) engages, summed over the realisations."""
    stop_fraction: dict[str, float]
    """Fraction of time each end-stop is engaged."""
    seats: dict[str, SeatMeasures]
    """ISO 2631-1 measures of the driver (``xp1``) and the rear passenger (``xp2``)."""
    events: tuple[EventResult, ...]
    passes: bool
    reasons: tuple[str, ...]
    """What failed, one sentence each (empty when it passes)."""
    limits: dict[str, float]
    """Table 3 limits used [SI units]."""
    max_force: tuple[float, float]
    """Actuator force limits [N]."""
    realisations: int
    duration: float
    """Length of each realisation after the start-up transient [s]."""
    dt: float
    """Time step [s]."""
    diverged: bool = False
    units: dict[str, str] = field(default_factory=lambda: dict(NONLINEAR_UNITS))
    judged: dict[str, str] = field(default_factory=dict)
    """Each Table 3 variable's verdict: ``pass``, ``fail`` or ``undecided`` (its interval
    holds the limit)."""
    undecided: tuple[str, ...] = ()
    """The Table 3 variables judged ``undecided``."""
    linear_loop: bool = False
    """The loop stayed linear on every realisation, and the limits were judged on the exact
    linear x90."""
    robustness: RobustnessMeasures | None = None
    """The loop's robustness measures (disk margin, slowest mode, static loads and offsets);
    each ``[robustness]`` limit of the scenario is judged (a failure is among
    :attr:`reasons`)."""
    tolerance: ToleranceCheck | None = None
    """The design on cars within their tolerances (actuator-gain corners and seeded model
    draws, :mod:`~halfcar_tune.compute.tolerance`); None when not checked. A failing car
    fails the design (its sentence is among :attr:`reasons`)."""

    @property
    def unsettled(self) -> tuple[str, ...]:
        """The events (``<label> at <speed> m/s``) whose responses have not settled by the
        final window: reported, not a criterion of :attr:`passes` (which asks for no limit
        cycle and no steady force above the maximum)."""
        return tuple(f"{e.event.label()} at {e.speed:g} m/s" for e in self.events
                     if e.settling_time is None)

    def event_verdict(self) -> str:
        """What the events showed, for the verdict's sentence: empty without events;
        ``every event settles``; or, when one has not settled, which (and that the settling
        is no criterion)."""
        if not self.events:
            return ""
        if not self.unsettled:
            return "every event settles"
        return (f"not settled by the final {FINAL_WINDOW:g} s window: "
                f"{', '.join(self.unsettled)} (settling is reported, not a criterion: no "
                "limit cycle and no steady force above the actuator's maximum is)")

    def to_dict(self) -> dict[str, Any]:
        """Everything as JSON-ready values (``None`` for an unsettled event and for every
        figure that is NaN, as after a divergence)."""
        return _json_safe({
            "design": self.design,
            "linear_x90": dict(self.linear_x90),
            "simulated_x90": dict(self.simulated_x90),
            "ci": dict(self.ci),
            "saturated_fraction": dict(self.saturated_fraction),
            "lift_off_fraction": dict(self.lift_off_fraction),
            "stop_hits": dict(self.stop_hits),
            "stop_fraction": dict(self.stop_fraction),
            "seats": {k: v.to_dict() for k, v in self.seats.items()},
            "events": [e.to_dict() for e in self.events],
            "passes": self.passes,
            "reasons": list(self.reasons),
            "limits": dict(self.limits),
            "max_force": {"f1": self.max_force[0], "f2": self.max_force[1]},
            "settings": {"realisations": self.realisations, "duration": self.duration,
                         "dt": self.dt},
            "diverged": self.diverged,
            "judged": dict(self.judged),
            "undecided": list(self.undecided),
            "linear_loop": self.linear_loop,
            "robustness": (self.robustness.to_dict() if self.robustness is not None
                           else None),
            "tolerance": self.tolerance.to_dict() if self.tolerance is not None else None,
            "units": dict(self.units),
        })

    @property
    def comfort(self) -> float:
        """Simulated comfort: the larger seat-acceleration x90 over its limit."""
        return max(self.simulated_x90[v] / self.limits[v] for v in ("xp1_acc", "xp2_acc"))


def _t95(dof: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


@dataclass(frozen=True)
class _Simulator:
    """How one controller meets a road: the road's grid and the simulation."""

    grid: Callable[[RoadProfile], RoadProfile]
    """The profile on the simulation's grid (the identity for a continuous gain)."""
    run: Callable[[RoadProfile, float, int], NonlinearResult]
    """``run(profile, settle, record_every)`` on a random road."""
    event: Callable[[RoadProfile], NonlinearResult]
    """The run over a road event, from rest (without sensor noise: the event's response is
    what is judged, and a noisy force would read as a limit cycle)."""
    linear_exact: bool = False
    """Without saturation, lift-off and stop contact the simulated loop is the one whose
    linear x90 were computed (so they are its exact x90)."""


def _event(plant: Plant, sim: _Simulator, ev: RoadEvent, *, dt: float, tail: float
           ) -> EventResult:
    s = plant.scenario
    speed = float(ev.speed) if ev.speed is not None else s.road.speed
    wb = plant.car.params.wheelbase
    lead = 0.5
    prof = sim.grid(event_profile(ev, wheelbase=wb, speed=speed, dt=dt, lead=lead, tail=tail))
    r = sim.event(prof)
    out = r.outputs
    peaks = {n: float(np.nanmax(np.abs(v))) for n, v in out.items()}
    t = r.t
    final = t >= t[-1] - FINAL_WINDOW
    leave = lead + (ev.resolved_length + wb) / speed
    unsettled = np.zeros(t.size, dtype=bool)
    for n in _SETTLING_RESPONSES:
        v = out[n]
        band = SETTLING_BAND * peaks[n]
        unsettled |= np.abs(v - np.mean(v[final])) > band
    after = t >= leave
    last_bad = t[after & unsettled]
    settling: float | None = float(last_bad[-1] - leave) if last_bad.size else 0.0
    if last_bad.size and last_bad[-1] >= t[-1] - FINAL_WINDOW:
        settling = None
    swing = tuple(float(0.5 * (np.max(out[f][final]) - np.min(out[f][final])))
                  for f in ("f1", "f2"))
    steady = tuple(float(np.mean(out[f"{f}_cmd"][final])) for f in ("f1", "f2"))
    fmax = r.hardware.max_force
    cycle = any(sw > LIMIT_CYCLE_FRACTION * m for sw, m in zip(swing, fmax, strict=True))
    return EventResult(
        event=ev, speed=speed, peaks=peaks, settling_time=settling,
        steady_force=(steady[0], steady[1]), residual_swing=(swing[0], swing[1]),
        limit_cycle=bool(cycle or r.diverged), saturated_fraction=r.saturated_fraction,
        lift_off_fraction=r.lift_off_fraction, stop_hits=r.stop_hits, diverged=bool(r.diverged),
    )


@dataclass(frozen=True)
class VerifySettings:
    """How a design is verified: built once (from the command line, or
    :data:`~halfcar_tune.study.verification.front.FRONT_SETTINGS` for a run's front) and
    passed whole.

    Attributes
    ----------
    realisations : int
        Independent road realisations (2 to :data:`MAX_REALISATIONS`, for the confidence
        interval).
    duration : float
        Length of each realisation after the start-up transient [s] (within
        :data:`DURATION_RANGE`).
    settle : float
        Start-up transient simulated first and left out [s].
    events : tuple of RoadEvent
        Road events, each on an otherwise flat road from rest.
    dt : float
        Largest time step [s].
    switches : Nonlinearities or None
        Which nonlinearities are on (None: all).
    event_tail : float or None
        Time simulated after the rear wheel leaves an event [s]; None: :func:`event_tail_for`
        the loop's slowest mode (five time constants, at least 10 s).
    record_every : int
        Steps between the samples the quantiles are taken from on the random road.
    model_draws : int or None
        Cars drawn within :data:`~halfcar_tune.compute.tolerance.TOLERANCES` (seeded from the
        verification's generator), checked with the six actuator-gain corners on the exact
        linear loop (stability and every Table 3 x90); None: no tolerance check.
    """

    realisations: int = 12
    duration: float = 600.0
    settle: float = 10.0
    events: tuple[RoadEvent, ...] = DEFAULT_EVENTS
    dt: float = DEFAULT_DT
    switches: Nonlinearities | None = None
    event_tail: float | None = None
    record_every: int = 4
    model_draws: int | None = MODEL_DRAWS

    def changed(self) -> dict[str, Any]:
        """The settings that differ from the defaults, by name (what a verdict's basis
        digests)."""
        base = VerifySettings()
        return {f.name: getattr(self, f.name) for f in fields(self)
                if getattr(self, f.name) != getattr(base, f.name)}

    def check(self, event_tail: float) -> None:
        """Refuse a bad setting (the message names it); ``event_tail`` is the tail the
        verification will use (this one's, or the loop's own).

        Raises
        ------
        ParameterError
            A setting out of its range.
        """
        _check_options(self.realisations, self.duration, event_tail, self.dt)
        _check_draws(self.model_draws)


def verify_design(plant: Plant, K: Any, *, rng: np.random.Generator, label: str = "design",
                  settings: VerifySettings = VerifySettings()) -> Verification:
    """Verify a gain in time domain with the car's nonlinearities, and on cars within their
    tolerances.

    Parameters
    ----------
    plant : Plant
        Prepared scenario (its calibrated road, ``[actuator]``, ``[stops]`` and limits).
    K : ndarray (2, 12)
        State-feedback gain ``u = -K x`` [N per unit of state].
    rng : numpy.random.Generator
        Source of the road realisations.
    label : str
        Name of the design in the result.
    settings : VerifySettings
        The roads, events, steps, nonlinearities and tolerance draws (a state gain on a
        scenario with an actuator lag has no tolerance check: its loop is not the
        continuous one).

    Raises
    ------
    EvaluationError
        The linear closed loop is unstable.
    ParameterError
        A bad option (the message names it).
    """
    K = np.asarray(K, dtype=float)
    from halfcar_tune.compute.robustness import (
        saturated_cases,
        state_feedback_robustness,
        state_saturated_cases,
    )
    from halfcar_tune.compute.tolerance import check_tolerances

    hw = hardware_of(plant)
    m = state_feedback_robustness(plant.car, K, actuator_bandwidth=hw.bandwidth)
    dense = (state_saturated_cases(plant.car, K, hw.bandwidth, saturated_cases(DENSE_POINTS))
             if plant.scenario.robustness.max_saturated_time_constant is not None else ())
    tail = (settings.event_tail if settings.event_tail is not None
            else event_tail_for(m.time_constant))
    settings.check(tail)
    sw = settings.switches if settings.switches is not None else Nonlinearities()
    linear = dict(zip(VARIABLES, covariance_x90(plant.aug, K).tolist(), strict=True))
    sim = _Simulator(
        grid=lambda prof: prof,
        run=lambda prof, settle_, every: simulate_nonlinear(
            plant, K, prof, switches=sw, hardware=hw, settle=settle_, record_every=every),
        event=lambda prof: simulate_nonlinear(plant, K, prof, switches=sw),
        linear_exact=hw.bandwidth is None or not sw.lag)
    v = _verify(plant, sim, linear, rng=rng, label=label, settings=settings, dt=settings.dt,
                event_tail=tail, record_every=settings.record_every)
    draws = _draws(rng, settings.model_draws, 0) if hw.bandwidth is None else ()
    return _with_robustness(v, plant, m, check_tolerances(plant, draws, K=K) if draws else None,
                            dense)


def verify_controller(
    plant: Plant, ctrl: LqgController, sp: SampledPlant, *, rng: np.random.Generator,
    label: str = "controller", settings: VerifySettings = VerifySettings(),
    schedule: Callable[[float], LqgController] | None = None,
) -> Verification:
    """Verify a sampled controller in time domain with the car's nonlinearities (the pass
    rule of :func:`verify_design`; the linear x90 are the sampled loop's exact ones), and on
    cars within their tolerances (each draw's sensors scaled too).

    The controller runs as on the car (:func:`~halfcar_tune.compute.nonlinear_sampled.
    simulate_sampled`: its sensors with their noise, its rate and delay, its command held
    and clipped); over the road events without the sensor noise (the event's own response
    is judged: the noise alone moves the force by more than the limit-cycle threshold of
    some designs). The road is generated on a grid four times finer than the largest step
    ``T / m <= dt`` that divides the sample time ``T`` and resampled onto it; the random
    roads are recorded at the sample instants.

    Parameters
    ----------
    ctrl : LqgController
        The controller (:func:`~halfcar_tune.compute.lqg.lqg_design` on ``sp``).
    sp : SampledPlant
        Its sampled plant.
    rng : numpy.random.Generator
        Source of the road realisations and of the sensor noise.
    schedule : callable, optional
        ``schedule(speed)``: the controller of the same weights designed for ``speed`` [m/s];
        a car within the tolerances at another speed runs it (the filter's road model and
        rear-wheel delay are that speed's; every car measures its speed). Without it the
        nominal controller meets every speed.

    The other parameters are those of :func:`verify_design` (``settings.record_every`` is
    one sample: the random roads are recorded at the sample instants).

    Raises
    ------
    EvaluationError
        The sampled loop is unstable.
    ParameterError
        A bad option.
    """
    from halfcar_tune.compute.lqg_statistics import evaluate_lqg
    from halfcar_tune.compute.nonlinear_sampled import simulate_sampled

    ev = evaluate_lqg(sp, ctrl)
    from halfcar_tune.compute.robustness import (
        lqg_robustness,
        lqg_saturated_cases,
        saturated_cases,
    )
    from halfcar_tune.compute.tolerance import check_tolerances

    measures = lqg_robustness(sp, ctrl)
    dense = (lqg_saturated_cases(sp, ctrl, saturated_cases(DENSE_POINTS))
             if plant.scenario.robustness.max_saturated_time_constant is not None else ())
    if dense and schedule is not None:
        dense += _scheduled_saturated_cases(plant, sp, schedule)
    tail = (settings.event_tail if settings.event_tail is not None
            else event_tail_for(measures.time_constant))
    settings.check(tail)
    sw = settings.switches if settings.switches is not None else Nonlinearities()
    hw = hardware_of(plant)
    linear = {k: float(v) for k, v in ev.x90.items()}
    T = ctrl.sample_time
    m = max(1, math.ceil(T / settings.dt - 1e-9))
    step = T / m

    def run(prof: RoadProfile, settle_: float, every: int) -> NonlinearResult:
        return simulate_sampled(plant, ctrl, sp, prof, rng=rng, switches=sw, hardware=hw,
                                settle=settle_, record_every=m if every > 1 else 1)

    def event(prof: RoadProfile) -> NonlinearResult:
        return simulate_sampled(plant, ctrl, sp, prof, rng=rng, switches=sw, hardware=hw,
                                noise=False)

    sim = _Simulator(grid=lambda prof: resample_profile(prof, step), run=run, event=event)
    v = _verify(plant, sim, linear, rng=rng, label=label, settings=settings, dt=step / 4,
                event_tail=tail, record_every=m)
    draws = _draws(rng, settings.model_draws, ctrl.B.shape[1])
    return _with_robustness(
        v, plant, measures,
        check_tolerances(plant, draws, controller=(sp, ctrl), schedule=schedule)
        if draws else None, dense)


def _scheduled_saturated_cases(plant: Plant, sp: SampledPlant,
                               schedule: Callable[[float], LqgController]
                               ) -> tuple[GainCase, ...]:
    """The saturated cases (:data:`~halfcar_tune.compute.robustness.SATURATED_GAINS`) of each
    other table speed's controller over the toleranced speeds, on its own speed's sampled
    plant, named ``at <v> m/s, <case>``: the controllers the car runs there (the search
    measured the nominal one)."""
    from dataclasses import replace

    from halfcar_tune.compute.robustness import lqg_saturated_cases
    from halfcar_tune.compute.tolerance import TOLERANCES
    from halfcar_tune.model.schedule import schedule_speeds
    from halfcar_tune.study.problem.objectives import plant_at_speed, sampled_plant

    nominal = plant.scenario.road.speed
    out: list[GainCase] = []
    for v in schedule_speeds(nominal, *TOLERANCES.speed):
        if v == nominal:
            continue
        sp_v = sampled_plant(plant_at_speed(plant, v), sp.wk)
        out += [replace(c, name=f"at {v:g} m/s, {c.name}")
                for c in lqg_saturated_cases(sp_v, schedule(v))]
    return tuple(out)


def _check_draws(model_draws: Any) -> None:
    if model_draws is None:
        return
    if (isinstance(model_draws, bool) or not isinstance(model_draws, int)
            or not 0 <= model_draws <= MAX_MODEL_DRAWS):
        raise ParameterError(f"model_draws must be a whole number 0-{MAX_MODEL_DRAWS} (or "
                             f"None: no tolerance check), got {model_draws!r}")


def _check_options(realisations: Any, duration: Any, event_tail: Any, dt: Any) -> None:
    if isinstance(realisations, bool) or not isinstance(realisations, int) or realisations < 2:
        raise ParameterError(f"realisations must be a whole number >= 2, got {realisations!r}")
    if realisations > MAX_REALISATIONS:
        raise ParameterError(f"realisations must be at most {MAX_REALISATIONS}, got "
                             f"{realisations!r}")
    for name, v in (("duration", duration), ("event_tail", event_tail), ("dt", dt)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise ParameterError(f"{name} must be a positive time in s, got {v!r}")
    lo, hi = DURATION_RANGE
    if not lo <= duration <= hi:
        raise ParameterError(f"duration must be from {lo:g} to {hi:g} s, got {duration!r} s")
    if event_tail <= FINAL_WINDOW:
        raise ParameterError(f"event_tail must exceed the final window of {FINAL_WINDOW} s, "
                             f"got {event_tail!r} s")


def _verify(plant: Plant, simulator: _Simulator, linear: dict[str, float], *,
            rng: np.random.Generator, label: str, settings: VerifySettings, dt: float,
            event_tail: float, record_every: int) -> Verification:
    """The simulations and the pass rule, for any controller ``sim`` runs (``dt``,
    ``event_tail`` and ``record_every`` as the controller needs them)."""
    realisations, duration, settle = settings.realisations, settings.duration, settings.settle
    events = settings.events
    s = plant.scenario
    hw = hardware_of(plant)
    q90: dict[str, list[float]] = {n: [] for n in NONLINEAR_OUTPUTS}
    sat, lift, stopf = np.zeros(2), np.zeros(2), np.zeros(2)
    hits = np.zeros(2, dtype=int)
    seat: dict[str, list[tuple[float, float, float]]] = {k: [] for k in _SEATS}
    diverged = False
    step = dt
    for _ in range(realisations):
        road = simulator.grid(generate_profile(s.road, wheelbase=plant.car.params.wheelbase,
                                         duration=duration + settle, dt=dt, rng=rng))
        step = road.dt
        r = simulator.run(road, settle, record_every)
        diverged |= r.diverged
        k = r.kept()
        for n, arr in r.outputs.items():
            q90[n].append(float(np.quantile(np.abs(arr[k]), 0.9)))
        sat += r.saturated_fraction
        lift += r.lift_off_fraction
        stopf += r.stop_fraction
        hits += r.stop_hits
        h = r.dt * r.record_every
        for seat_name, out in _SEATS.items():
            a = r.outputs[out][k]
            rms = float(np.sqrt(np.mean(a * a)))
            seat[seat_name].append((rms, float(np.max(np.abs(a))) / rms if rms else 0.0,
                                    float(np.sum(a**4) * h) ** 0.25))
    tq = _t95(realisations - 1)
    sim = {n: float(np.mean(v)) for n, v in q90.items()}
    ci = {n: float(tq * np.std(v, ddof=1) / math.sqrt(realisations)) for n, v in q90.items()}
    seats = {n: SeatMeasures(*(float(np.mean([m[i] for m in ms])) for i in range(3)))
             for n, ms in seat.items()}
    event_results = tuple(_event(plant, simulator, ev, dt=dt, tail=event_tail)
                          for ev in events)
    limits = s.limits.as_dict()
    reasons: list[str] = []
    if diverged:
        reasons.append("the simulation diverged (a state left +-1000 SI units)")
    unit = NONLINEAR_UNITS
    linear_loop = (simulator.linear_exact and not diverged and not sat.any()
                   and not lift.any() and not stopf.any() and not hits.any())
    judged: dict[str, str] = {}
    for var in TABLE3_VARIABLES:
        key = f"{var}_cmd" if var in ("f1", "f2") else var
        lim, u = limits[var], unit[var]
        what = "commanded force" if key != var else "simulated"
        extra = ""
        if key != var:
            i = 0 if var == "f1" else 1
            extra = f"; the actuator saturates {100 * sat[i] / realisations:.3g} % of the time"
        if linear_loop:
            judged[var] = "fail" if linear[var] > lim * (1 + _LINEAR_TOLERANCE) else "pass"
            if judged[var] == "fail":
                reasons.append(
                    f"{var}: linear x90 {linear[var]:.4g} {u} exceeds the limit {lim:g} {u} (the "
                    "loop stayed linear on every road, so the linear x90 is exact; simulated "
                    f"{sim[key]:.4g} +- {ci[key]:.2g})")
        elif sim[key] - ci[key] > lim:
            judged[var] = "fail"
            reasons.append(
                f"{var}: {what} x90 {sim[key]:.4g} +- {ci[key]:.2g} {u} exceeds the limit "
                f"{lim:g} {u} (linear x90 {linear[var]:.4g}){extra}")
        elif sim[key] + ci[key] > lim:
            judged[var] = "undecided"
            reasons.append(
                f"{var}: {what} x90 {sim[key]:.4g} +- {ci[key]:.2g} {u} is not below the limit "
                f"{lim:g} {u} with 95 % confidence ({realisations} realisations; linear x90 "
                f"{linear[var]:.4g}){extra}")
        else:
            judged[var] = "pass"
    for e in event_results:
        if e.diverged:
            reasons.append(f"{e.event.label()} at {e.speed:g} m/s: the simulation diverged (a "
                           "state left +-1000 SI units)")
            continue
        if e.limit_cycle:
            reasons.append(
                f"{e.event.label()} at {e.speed:g} m/s: limit cycle, the force still swings "
                f"+-{max(e.residual_swing):.4g} N {event_tail - FINAL_WINDOW:g} s after it (a "
                "cycle, or a transient slower than that)")
        for i, force in enumerate(e.steady_force):
            if abs(force) > hw.max_force[i]:
                reasons.append(
                    f"{e.event.label()} at {e.speed:g} m/s: steady force f{i + 1} {force:.4g} N "
                    f"above the actuator's maximum {hw.max_force[i]:g} N")
    return Verification(
        design=label, linear_x90=linear, simulated_x90=sim, ci=ci,
        saturated_fraction={"f1": float(sat[0] / realisations),
                            "f2": float(sat[1] / realisations)},
        lift_off_fraction={"tyre1": float(lift[0] / realisations),
                           "tyre2": float(lift[1] / realisations)},
        stop_hits={"stop1": int(hits[0]), "stop2": int(hits[1])},
        stop_fraction={"stop1": float(stopf[0] / realisations),
                       "stop2": float(stopf[1] / realisations)},
        seats=seats, events=event_results, passes=not reasons, reasons=tuple(reasons),
        limits=limits, max_force=hw.max_force, realisations=realisations,
        duration=float(duration), dt=float(step), diverged=diverged, judged=judged,
        undecided=tuple(v for v, j in judged.items() if j == "undecided"),
        linear_loop=bool(linear_loop),
    )


def verify(weights: Any = None, method: str = "adm", scenario: Any = "paper", *,
           seed: int = 0, **options: Any) -> Verification:
    """:func:`verify_design` of one LQR design, by weights (the public API).

    Parameters
    ----------
    weights : dict or Weights, optional
        Keyed by the Table 5 names; missing keys take the scenario's weights.
    method : {"passive", "cm", "adm"}
        The design.
    scenario : str or Scenario
        A bundled scenario's name, a path to a TOML file, or a :class:`Scenario`.
    seed : int
        Seed of the road realisations (``numpy.random.default_rng(seed)``).
    **options
        ``label``, and the fields of :class:`VerifySettings` (``realisations``,
        ``duration``, ``events``, ...), gathered into one settings object.

    Raises
    ------
    ParameterError
        An option that is no setting, or a bad value.
    """
    from halfcar_tune.compute.evaluate import make_design, prepare
    from halfcar_tune.model.scenario import Weights

    plant = prepare(scenario)
    if weights is None or isinstance(weights, Weights):
        w = weights or plant.scenario.weights
    else:
        w = Weights.from_mapping(dict(weights), base=plant.scenario.weights)
    d = make_design(plant, method, w)
    label = str(options.pop("label", f"{method} design"))
    names = {f.name for f in fields(VerifySettings)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise ParameterError(f"verify: unknown option {unknown[0]!r} (known: label, "
                             f"{', '.join(sorted(names))})")
    if "events" in options:
        options["events"] = tuple(options["events"])
    return verify_design(plant, d.K, rng=np.random.default_rng(seed), label=label,
                         settings=VerifySettings(**options))
