"""Everything a study's report shows, collected once as typed, frozen data.

:func:`collect_report_data` reads like a recipe, in the manner of pvlib's
``ModelChain.run_model``: load the study's trials, choose the designs, evaluate the paper's
designs, compute the weight importances, simulate, estimate the road's spectrum, compute the
frequency responses and read the bound. Each step is a named function over typed inputs; the
result, :class:`ReportData`, is all :mod:`halfcar_tune.output.report` renders (Markdown, HTML,
plots, CSVs), so each renderer can be tested on data built by hand.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import optuna
import pandas as pd
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import Plant, evaluate_design, make_design, prepare
from halfcar_tune.compute.lmi_result import BoundResult
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.errors import StudyError
from halfcar_tune.model.scenario import Scenario, Weights
from halfcar_tune.model.vehicle import static_deflection
from halfcar_tune.study.problem.design_spec import as_state_feedback
from halfcar_tune.study.problem.front import FrontQuality, hypervolume_history
from halfcar_tune.study.problem.objectives import OBJECTIVES, measure, measures_from_x90
from halfcar_tune.study.problem.objectives import design as objectives_design
from halfcar_tune.study.store.opening import study_controller, study_hardware_scenario
from halfcar_tune.study.tables.results import (
    best_feasible_designs,
    pareto_frame,
    row_design,
    trials_frame,
)
from halfcar_tune.study.verification.verify import VerifySettings
from halfcar_tune.study.yardsticks.direct import DirectGain
from halfcar_tune.study.yardsticks.yardstick import (
    CheckedBound,
    checked_bound,
    checked_direct,
    scenario_caps,
)

if TYPE_CHECKING:
    from halfcar_tune.compute.design import Design
    from halfcar_tune.compute.nonlinear import NonlinearResult
    from halfcar_tune.model.events import RoadEvent
    from halfcar_tune.study.verification.verify import Verification
    from halfcar_tune.study.views.robust_view import RobustView
    from halfcar_tune.study.views.sensors_view import SensorView

__all__ = [
    "VERIFY_SETTINGS",
    "EventHistories",
    "FrequencyResponses",
    "ReportData",
    "ReportDesign",
    "RoadSpectrum",
    "TrialCounts",
    "VerificationView",
    "choose_designs",
    "collect_report_data",
    "design_gain_measures",
    "event_histories",
    "knee_point",
    "require_complete_trial",
    "time_histories",
    "verification_rng",
    "verifications",
]

SIMULATION_DT = 2e-3
"""Time step of the road whose spectrum is shown [s] (the default of
:func:`~halfcar_tune.compute.simulate.simulate`), and of the recorded time histories."""
HISTORY_SETTLE = 20.0
"""Start-up of the time histories, simulated and not shown [s]."""
HISTORY_EVENT_KIND = "step"
"""The road event of the report's event figure (its default size, at the scenario's speed):
the step shows the steady force a gain asks for after it."""
ROAD_PSD_DURATION = 1000.0
"""Length of the road record whose Welch spectrum is shown [s] (20 km at 20 m/s)."""
ROAD_PSD_SEGMENT = 2**14
"""Welch segment length [samples] (655 m at 0.04 m spacing: resolution 1.5e-3 cycle/m)."""
RESPONSE_FREQUENCIES = (0.1, 50.0, 600)
"""Frequency grid of the responses: from, to [Hz] and number of points (log-spaced)."""
VERIFY_SETTINGS = VerifySettings(realisations=8, duration=60.0)
"""Settings of :func:`~halfcar_tune.study.verification.verify.verify_design` for the report's
designs: eight road realisations of 60 s after the start-up and the default road events. A
design passes only when each Table 3 x90 is below its limit with 95 % confidence (or, where
the loop stayed linear, its exact linear x90 is); the report states the widest interval it
shows. ``halfcar-tune verify`` runs the full-length check of one design."""
VERIFIED_LABELS = ("Table 5 ADM", "best comfort", "best handling", "best force", "knee point")
"""The designs of the report's verification section, by label."""


@dataclass(frozen=True)
class ReportDesign:
    """One design of the report's table: its weights, gain and results."""

    label: str
    """``passive``, ``Table 5 CM``, ``Table 5 ADM``, ``best comfort``, ``best handling``,
    ``best force`` or ``knee point``."""
    trial: int | None
    """Trial number in the study (None for the paper's designs)."""
    method: str
    """``passive``, ``cm`` or ``adm``."""
    weights: Weights | GainSpec | None
    """The ten Table 5 weights [-], or the gain of a gain design (None for passive, which
    has none)."""
    gain: NDArray[np.float64]
    """``K`` of ``u = -K x``, 2 x 12: rows ``f1, f2``, columns
    :data:`~halfcar_tune.model.vehicle.STATES` [N/m, N/rad, N s/m, N s/rad]; zero for
    passive."""
    x90: Mapping[str, float]
    """90 % bound of every response of :data:`~halfcar_tune.compute.augmented.VARIABLES`
    [SI units]."""
    objectives: Mapping[str, float]
    """``comfort, handling, force`` [-]."""
    gain_measures: Mapping[str, float] = field(default_factory=dict)
    """The gain's :data:`~halfcar_tune.study.tables.results.GAIN_COLUMNS`
    (:func:`design_gain_measures`): ``min_damping`` [-], ``gain_position`` [N/m, N/rad],
    ``gain_rate`` [N s/m, N s/rad], ``step_force_f1, f2`` and ``noise_force_f1, f2`` [N]
    (empty when not computed)."""

    @property
    def name(self) -> str:
        """The label, with the trial number when there is one (``best comfort #145``)."""
        return self.label if self.trial is None else f"{self.label} #{self.trial}"


@dataclass(frozen=True)
class TrialCounts:
    """How many trials of each kind the study holds."""

    complete: int
    feasible: int
    """Complete trials meeting every Table 3 limit."""
    failed: int
    pareto: int
    """Designs on the feasible Pareto front."""
    refined: int = 0
    """Complete trials that are local refinements."""
    evaluations: int = 0
    """Design evaluations spent, refinements' inner ones included."""


@dataclass(frozen=True)
class RoadSpectrum:
    """The generated road's spectrum against the scenario's."""

    n: NDArray[np.float64]
    """Spatial frequency [cycle/m], from 0 to the Nyquist frequency."""
    measured: NDArray[np.float64]
    """Welch estimate of the front-wheel profile's one-sided PSD [m^3]."""
    target: NDArray[np.float64]
    """The scenario's continuous spectrum ``Gd(n)`` [m^3]."""
    sampled: NDArray[np.float64]
    """Exact spectrum of the sampled profile (``Gd`` folded about the Nyquist frequency,
    :meth:`~halfcar_tune.model.road.RoadParams.sampled_psd`) [m^3]."""
    spacing: float
    """Distance between samples, ``V dt`` [m]."""
    length: float
    """Length of the record [m]."""

    @property
    def nyquist(self) -> float:
        """``1 / (2 spacing)`` [cycle/m]."""
        return 0.5 / self.spacing


@dataclass(frozen=True)
class FrequencyResponses:
    """Responses per unit front-wheel road height, per design."""

    f: NDArray[np.float64]
    """Frequency [Hz]."""
    responses: Mapping[str, Mapping[str, NDArray[np.complex128]]]
    """Design name -> variable -> complex response [variable's unit per m]."""


@dataclass(frozen=True)
class EventHistories:
    """Designs driven over one road event with the car's nonlinearities."""

    event: RoadEvent
    speed: float
    """Speed over the event [m/s]."""
    lead: float
    """Time on the flat road before the front wheel reaches the event [s]."""
    runs: Mapping[str, NonlinearResult]
    """Design name -> simulation from rest (its ``t`` from 0 [s])."""


@dataclass(frozen=True)
class VerificationView:
    """The report's designs verified in time domain with the car's nonlinearities."""

    results: Mapping[str, Verification]
    """Design name -> its verification, in the order of :attr:`ReportData.designs`."""
    errors: Mapping[str, str]
    """Design name -> why it could not be simulated (an unstable closed loop)."""
    realisations: int
    """Road realisations per design."""
    duration: float
    """Length of each realisation after the start-up [s]."""
    seed: int
    """The report's seed; every design is simulated on the same realisations
    (:func:`verification_rng`)."""


@dataclass(frozen=True)
class ReportData:
    """What a study's report shows (see :func:`collect_report_data`)."""

    study_name: str
    method: str
    """The study's design method (``cm`` or ``adm``)."""
    mode: str
    """``pareto`` or ``penalty``."""
    comfort: str
    """The comfort measure, as stored in the study (``raw`` or ``wk``)."""
    scenario: Scenario
    """The study's scenario, calibrated (its road is the one evaluated)."""
    static_tyre_deflection: Mapping[str, float]
    """``tyre1, tyre2``: the static tyre compressions that ``handling`` divides by [m]."""
    trials: pd.DataFrame
    """Every trial (:func:`~halfcar_tune.study.tables.results.trials_frame`)."""
    front: pd.DataFrame
    """The feasible Pareto front, sorted by comfort."""
    counts: TrialCounts
    references: tuple[ReportDesign, ...]
    """Passive and the paper's Table 5 CM and ADM designs."""
    chosen: tuple[ReportDesign, ...]
    """Best comfort, best handling, best force and the knee point of the front (empty if
    no trial is feasible)."""
    importances: Mapping[str, Mapping[str, float]]
    """Objective -> weight -> PED-ANOVA importance [-] (empty with fewer than 10 trials)."""
    time_histories: Mapping[str, NonlinearResult]
    """Design name -> simulation with the car's nonlinearities
    (:func:`~halfcar_tune.compute.nonlinear.simulate_nonlinear`: the exerted forces clipped
    at ``max_force``), all on one seeded road (:func:`time_histories`)."""
    road_spectrum: RoadSpectrum
    responses: FrequencyResponses
    bound: BoundResult | None
    """The cached LMI bound, checked against its own gain and the study's designs (None when
    not computed, or for the Wk comfort measure)."""
    direct: DirectGain | None
    """The cached direct-gain optimum of this scenario and method, checked (None if not
    computed)."""
    yardstick_notes: tuple[str, ...]
    """Where :attr:`bound` and :attr:`direct` came from and how they were checked, one line
    each (an entry that failed its check, and its recomputation, included)."""
    hypervolume: NDArray[np.float64] | None
    """Hypervolume of the feasible front after each complete trial, in trial-number order
    (reference point (1, 1, 1); None in penalty mode)."""
    seed: int
    """Seed of the road of the time histories and the spectrum."""
    robust: RobustView | None = None
    """On a scenario with operating conditions: the chosen designs on every condition and
    the per-condition bounds (None for a nominal scenario). The x90 and objectives of
    :attr:`references` and :attr:`chosen` are then the worst case over the conditions, and
    :attr:`bound` and :attr:`direct` (nominal yardsticks) are None."""
    events: EventHistories | None = None
    """Passive, Table 5 ADM and best comfort over :data:`HISTORY_EVENT_KIND` (None when not
    collected)."""
    verification: VerificationView | None = None
    """Table 5 ADM and the chosen designs verified with the car's nonlinearities (None when
    not collected)."""
    sensors: SensorView | None = None
    """An LQG study's sensors, its ladder of information and its designs' sensor cost
    (None for a state-feedback study)."""
    table3_bound: BoundResult | None = None
    """When :attr:`bound` is the bound that holds the scenario's x90 caps as well: the
    Table 3 bound alone (None otherwise)."""

    @property
    def designs(self) -> tuple[ReportDesign, ...]:
        """The designs of the report's table: references, then the chosen ones."""
        return self.references + self.chosen

    @property
    def best_feasible_comfort(self) -> float:
        """Least comfort of a feasible trial (NaN if none is feasible)."""
        feas = self.trials[self.trials["feasible"]]
        return float(feas["comfort"].min()) if not feas.empty else float("nan")


# ----------------------------------------------------------------------------- the steps
def require_complete_trial(study: optuna.Study) -> None:
    """Raise :class:`StudyError` unless ``study`` holds a complete trial to report on."""
    if not study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        raise StudyError(f"study {study.study_name!r} has no complete trial: nothing to report")


def knee_point(front: pd.DataFrame) -> int:
    """Index (into ``front``) of the Pareto design nearest the ideal point, each objective
    normalised to [0, 1] over the front."""
    pts = front[list(OBJECTIVES)].to_numpy(dtype=float)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    return int(np.argmin(np.linalg.norm((pts - lo) / span, axis=1)))


def design_gain_measures(plant: Plant, design: Design) -> dict[str, float]:
    """What the tables show of a design's gain, as ``trials.csv`` does
    (:func:`~halfcar_tune.study.problem.objectives.gain_summary`): the least closed-loop
    damping ratio [-], the largest position and rate gains [N/m, N s/m], the steady forces
    after a road step under both wheels (the scenario's ``[buildable] step_height``, else
    :data:`~halfcar_tune.study.problem.objectives.STEP_HEIGHT_SHOWN`) and the force s.d.
    from sensor noise [N]."""
    from halfcar_tune.compute.buildable import gain_measures
    from halfcar_tune.study.problem.objectives import STEP_HEIGHT_SHOWN, gain_summary

    b = plant.scenario.buildable
    g = gain_measures(plant.car, design.K, design.eigvals,
                      step_height=b.step_height or STEP_HEIGHT_SHOWN,
                      position_noise=b.position_noise, rate_noise=b.rate_noise)
    return gain_summary(design, g)


def _from_row(plant: Plant, method: str, label: str, row: pd.Series) -> ReportDesign:
    weights = row_design(row)
    # the continuous design of the weights (an LQG regulator gain's on the whole state): the
    # gain columns, time histories and frequency responses of an LQG study show it
    design = objectives_design(plant, method, as_state_feedback(weights))
    return ReportDesign(
        label=label, trial=int(row["number"]), method=method, weights=weights,
        gain=design.K,
        x90={v: float(row[f"x90_{v}"]) for v in VARIABLES},
        objectives={k: float(row[k]) for k in OBJECTIVES},
        gain_measures=design_gain_measures(plant, design),
    )


def choose_designs(plant: Plant, method: str, front: pd.DataFrame) -> tuple[ReportDesign, ...]:
    """Best comfort, best handling, best force and the knee point of the Pareto front, each
    with its stored x90 and objectives and its gain recomputed from its weights."""
    if front.empty:
        return ()
    rows = [(f"best {k}", front.loc[front[k].idxmin()]) for k in OBJECTIVES]
    rows.append(("knee point", front.iloc[knee_point(front)]))
    return tuple(_from_row(plant, method, label, row) for label, row in rows)


def reference_designs(plant: Plant, comfort: str) -> tuple[ReportDesign, ...]:
    """Passive and the paper's Table 5 CM and ADM designs on the scenario."""
    out = []
    for label, m in (("passive", "passive"), ("Table 5 CM", "cm"), ("Table 5 ADM", "adm")):
        design = make_design(plant, m)
        if plant.scenario.conditions is not None:  # the worst case over the conditions
            meas = measure(plant, m, plant.scenario.weights, comfort=comfort)
        else:
            ev = evaluate_design(plant, design)
            meas = measures_from_x90(plant, ev.x90, comfort=comfort)
        out.append(ReportDesign(
            label=label, trial=None, method=m,
            weights=None if m == "passive" else plant.scenario.weights, gain=design.K,
            x90=meas.x90, objectives={k: getattr(meas, k) for k in OBJECTIVES},
            gain_measures=design_gain_measures(plant, design)))
    return tuple(out)


def trial_counts(trials: pd.DataFrame, front: pd.DataFrame,
                 quality: FrontQuality | None = None) -> TrialCounts:
    """Complete, feasible, failed and Pareto counts of a trials frame (and the refinement
    counts of ``quality``)."""
    states = trials["state"]
    return TrialCounts(complete=int((states == "COMPLETE").sum()),
                       feasible=int(trials["feasible"].sum()),
                       failed=int((states == "FAIL").sum()), pareto=len(front),
                       refined=quality.refined if quality else 0,
                       evaluations=quality.evaluations if quality else 0)


def _objective(i: int) -> Callable[[optuna.trial.FrozenTrial], float]:
    def target(t: optuna.trial.FrozenTrial) -> float:
        return float(t.values[i])

    return target


def importances(study: optuna.Study, objectives: list[str]) -> dict[str, dict[str, float]]:
    """PED-ANOVA importance of each weight for each objective (or the penalty score); empty
    below 10 complete trials, an objective left out where the evaluator cannot rank."""
    from optuna.importance import PedAnovaImportanceEvaluator, get_param_importances

    out: dict[str, dict[str, float]] = {}
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if len(complete) < 10:
        return out
    for i, k in enumerate(objectives):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "low target values": intended
                out[k] = get_param_importances(
                    study, evaluator=PedAnovaImportanceEvaluator(),
                    target=_objective(i), normalize=True)
        except (RuntimeError, ValueError):
            continue
    return out


def _shown(references: tuple[ReportDesign, ...], chosen: tuple[ReportDesign, ...]
           ) -> list[ReportDesign]:
    """The designs of the time histories and frequency responses: passive, Table 5 ADM and
    the search's best comfort."""
    refs = [d for d in references if d.label in ("passive", "Table 5 ADM")]
    return refs + [d for d in chosen if d.label == "best comfort"]


def _design(plant: Plant, d: ReportDesign) -> Design:
    return (make_design(plant, "passive") if d.weights is None
            else objectives_design(plant, d.method, as_state_feedback(d.weights)))


def time_histories(plant: Plant, designs: Sequence[ReportDesign], *, seed: int,
                   duration: float) -> dict[str, NonlinearResult]:
    """Each design simulated with the car's nonlinearities for ``duration`` [s] after a
    start-up of :data:`HISTORY_SETTLE` on one road drawn from ``seed``.

    The road is :func:`~halfcar_tune.model.road.generate_profile` at the nonlinear
    simulation's step (:data:`~halfcar_tune.compute.nonlinear.DEFAULT_DT`) from
    ``numpy.random.default_rng(road_seed)``; the histories are recorded every
    :data:`SIMULATION_DT`.
    """
    from halfcar_tune.compute.nonlinear import DEFAULT_DT, simulate_nonlinear
    from halfcar_tune.model.road import generate_profile

    road = generate_profile(plant.scenario.road, wheelbase=plant.car.params.wheelbase,
                            duration=duration + HISTORY_SETTLE, dt=DEFAULT_DT,
                            rng=np.random.default_rng(_road_seed(seed)))
    every = max(1, round(SIMULATION_DT / road.dt))
    return {d.name: simulate_nonlinear(plant, _design(plant, d).K, road,
                                       settle=HISTORY_SETTLE, record_every=every)
            for d in designs}


def event_histories(plant: Plant, designs: Sequence[ReportDesign], *,
                    kind: str = HISTORY_EVENT_KIND, lead: float = 0.5, tail: float = 6.0
                    ) -> EventHistories:
    """Each design driven from rest over the default road event ``kind`` at the scenario's
    speed, with the car's nonlinearities (recorded every :data:`SIMULATION_DT`).

    Parameters
    ----------
    kind : str
        One of :data:`~halfcar_tune.model.events.EVENT_KINDS`.
    lead, tail : float
        Flat road before the front wheel reaches the event and after the rear wheel leaves
        it [s].
    """
    from halfcar_tune.compute.nonlinear import DEFAULT_DT, simulate_nonlinear
    from halfcar_tune.model.events import RoadEvent, event_profile

    event = RoadEvent(kind)
    speed = plant.scenario.road.speed
    prof = event_profile(event, wheelbase=plant.car.params.wheelbase, speed=speed,
                         dt=DEFAULT_DT, lead=lead, tail=tail)
    every = max(1, round(SIMULATION_DT / prof.dt))
    return EventHistories(event=event, speed=speed, lead=lead, runs={
        d.name: simulate_nonlinear(plant, _design(plant, d).K, prof, record_every=every)
        for d in designs})


def _road_seed(seed: int) -> int:
    return int(np.random.default_rng(seed).integers(2**63))


def verification_rng(seed: int) -> np.random.Generator:
    """The source of the verification's road realisations for the report's ``seed`` (a
    fresh one per design, so every design meets the same roads)."""
    return np.random.default_rng([_road_seed(seed), 20])


def verifications(plant: Plant, designs: Sequence[ReportDesign], *, seed: int,
                  settings: VerifySettings = VERIFY_SETTINGS,
                  controller: str = "state") -> VerificationView:
    """:func:`~halfcar_tune.study.verification.verify.verify_design` of each design whose
    label is in :data:`VERIFIED_LABELS`, with ``settings``, on the realisations of
    :func:`verification_rng`.

    Parameters
    ----------
    plant : Plant
        The prepared scenario (its nominal plant on a scenario with operating conditions).
    designs : sequence of ReportDesign
        The report's designs (the others are left out).
    seed : int
        The report's seed.
    settings : VerifySettings
        How each design is verified.
    controller : {"state", "lqg"}
        ``lqg``: each design's sampled LQG controller, run as on the car
        (:func:`~halfcar_tune.study.verification.verify.verify_controller`).
    """
    from halfcar_tune.errors import DesignError, EvaluationError
    from halfcar_tune.study.verification.verify import verify_controller, verify_design

    def check(d: ReportDesign) -> Verification:
        if controller == "lqg" and isinstance(d.weights, Weights):
            from halfcar_tune.study.problem.objectives import (
                lqg_controller,
                sampled_plant,
                speed_schedule,
            )

            sp = sampled_plant(plant)
            ctrl = lqg_controller(plant, d.method, d.weights, sp)
            return verify_controller(plant, ctrl, sp, rng=verification_rng(seed),
                                     label=d.name,
                                     schedule=speed_schedule(plant, d.method, d.weights),
                                     settings=settings)
        return verify_design(plant, d.gain, rng=verification_rng(seed), label=d.name,
                             settings=settings)

    results: dict[str, Verification] = {}
    errors: dict[str, str] = {}
    for d in designs:
        if d.label not in VERIFIED_LABELS:
            continue
        try:
            results[d.name] = check(d)
        except (DesignError, EvaluationError) as exc:
            errors[d.name] = " ".join(str(exc).split())
    return VerificationView(results=results, errors=errors,
                            realisations=settings.realisations,
                            duration=float(settings.duration), seed=seed)


def road_spectrum(plant: Plant, *, seed: int) -> RoadSpectrum:
    """Welch PSD of a generated front-wheel profile at the simulations' step, beside the
    scenario's spectrum and the exact spectrum of the sampled profile."""
    from scipy.signal import welch

    from halfcar_tune.model.road import generate_profile

    road = plant.scenario.road
    profile = generate_profile(road, wheelbase=plant.car.params.wheelbase,
                               duration=ROAD_PSD_DURATION, dt=SIMULATION_DT,
                               rng=np.random.default_rng(_road_seed(seed)))
    dx = profile.speed * profile.dt
    n, pxx = welch(profile.y1, fs=1 / dx, nperseg=ROAD_PSD_SEGMENT)
    return RoadSpectrum(n=n, measured=pxx, target=road.spatial_psd(n),
                        sampled=road.sampled_psd(n, dx), spacing=dx,
                        length=profile.y1.size * dx)


def frequency_responses(plant: Plant, designs: list[ReportDesign]) -> FrequencyResponses:
    """Every response per unit front-wheel road height on :data:`RESPONSE_FREQUENCIES`."""
    from halfcar_tune.compute.independent_x90 import frequency_response

    lo, hi, num = RESPONSE_FREQUENCIES
    f = np.geomspace(lo, hi, int(num))
    return FrequencyResponses(f=f, responses={
        d.name: frequency_response(plant.car, plant.scenario.road, d.gain, f) for d in designs})


# ----------------------------------------------------------------------------- the recipe
def report_plant(study: optuna.Study) -> Plant:
    """The plant the report computes and simulates: the study's car with its own hardware
    (``[actuator]`` lag and force limit, ``[stops]``), so that its verification is exactly
    what ``verify --scenario`` of the study's scenario gives.

    Raises
    ------
    StudyError
        The study records no hardware, or its stored model is invalid.
    """
    return prepare(study_hardware_scenario(study))


def collect_report_data(study: optuna.Study, *, seed: int = 0, duration: float = 60.0
                        ) -> ReportData:
    """Collect everything the report of ``study`` shows.

    Parameters
    ----------
    study : optuna.Study
        A study made by :func:`~halfcar_tune.study.engine.search.tune`.
    seed : int
        Seed of the road of the time histories and the road spectrum.
    duration : float
        Simulated time of the time histories after the transient [s].

    Raises
    ------
    StudyError
        The study holds no complete trial, records no hardware, or its stored model is
        invalid.
    """
    require_complete_trial(study)
    attrs = study.user_attrs
    method = str(attrs.get("method", "adm"))
    mode = str(attrs.get("mode", "pareto"))
    comfort = str(attrs.get("comfort", "raw"))
    plant = report_plant(study)
    trials = trials_frame(study)
    front = pareto_frame(trials)
    references = reference_designs(plant, comfort)
    chosen = choose_designs(plant, method, front)
    shown = _shown(references, chosen)
    static = static_deflection(plant.car)
    robust = None
    if plant.scenario.conditions is not None:
        from halfcar_tune.study.views.robust_view import collect_robust_view

        robust = collect_robust_view(study, plant, method, comfort, trials,
                                     controller=study_controller(study))
    feas = trials[trials["feasible"]]
    best = float(feas["comfort"].min()) if not feas.empty else math.nan
    checked = checked_bound(plant, best) if comfort == "raw" and robust is None else None
    table3: BoundResult | None = None
    direct = None
    sensors = None
    if study_controller(study) == "lqg":  # the direct gain is a continuous state gain
        from halfcar_tune.study.views.sensors_view import collect_sensor_view

        b = checked.result if checked is not None else None
        picked = {d.label: d.trial for d in chosen if d.trial is not None}
        sensors = collect_sensor_view(
            plant, method, comfort, front, picked,
            lmi_bound=b.comfort if b is not None and b.feasible else None, best=best)
    elif robust is None:
        bound = checked.result if checked is not None else None
        if (checked is not None and bound is not None and bound.feasible
                and scenario_caps(plant.scenario)):
            capped = checked_bound(plant, best, caps=True)  # cached by the run, if any
            if capped.result is not None and capped.result.feasible:
                table3, bound = bound, capped.result
                checked = CheckedBound(bound, (*checked.notes, *capped.notes))
        direct = checked_direct(
            plant, best_feasible_designs(trials, 3), method=method, comfort=comfort,
            solve="if-failed", best_design=best,
            bound=bound.comfort if bound is not None and bound.feasible else math.nan)
    return ReportData(
        study_name=study.study_name, method=method, mode=mode, comfort=comfort,
        scenario=plant.scenario,
        static_tyre_deflection={"tyre1": static["tyre1"], "tyre2": static["tyre2"]},
        trials=trials, front=front,
        counts=trial_counts(trials, front, FrontQuality.of(study)),
        references=references, chosen=chosen,
        importances=importances(study, list(OBJECTIVES) if mode == "pareto" else ["score"]),
        time_histories=time_histories(plant, shown, seed=seed, duration=duration),
        events=event_histories(plant, shown),
        road_spectrum=road_spectrum(plant, seed=seed),
        responses=frequency_responses(plant, shown),
        bound=checked.result if checked is not None else None,
        table3_bound=table3,
        direct=direct.result if direct is not None else None,
        yardstick_notes=(*(checked.notes if checked is not None else ()),
                         *(direct.notes if direct is not None else ())),
        hypervolume=_hypervolume_history(trials) if mode == "pareto" else None,
        seed=seed,
        robust=robust,
        verification=verifications(plant, (*references, *chosen), seed=seed,
                                   controller="lqg" if sensors is not None else "state"),
        sensors=sensors,
    )


def _hypervolume_history(trials: pd.DataFrame) -> NDArray[np.float64]:
    done = trials[trials["state"] == "COMPLETE"].sort_values("number")
    return hypervolume_history(done[list(OBJECTIVES)].to_numpy(dtype=float),
                               done["feasible"].to_numpy(dtype=bool))
