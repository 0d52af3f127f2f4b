"""What a search is: its configuration, its samplers, its warm start and its seeds."""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import optuna
from optuna.distributions import BaseDistribution, FloatDistribution
from optuna.study import StudyDirection

from halfcar_tune.errors import ParameterError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Scenario, Weights
from halfcar_tune.study.problem import DEFAULT_STORAGE
from halfcar_tune.study.problem.objectives import CONTROLLERS

__all__ = [
    "COMFORTS",
    "CONTROLLERS",
    "DEFAULT_BOUNDS",
    "MODES",
    "SAMPLERS",
    "SCENARIO_WEIGHTS",
    "SearchConfig",
    "default_study_name",
    "make_sampler",
    "resolve_controller",
    "resolve_sampler",
    "warm_start",
    "worker_seed",
]

MODES = ("pareto", "penalty")
SAMPLERS = ("auto", "tpe", "nsga2", "qmc", "random")
COMFORTS = ("raw", "wk")
METHODS = ("cm", "adm")
DEFAULT_BOUNDS = (1e-3, 1e3)
"""Default search box of every weight (log-uniform)."""


def default_study_name(scenario: str, method: str, mode: str, comfort: str = "raw",
                       controller: str = "state") -> str:
    """``<scenario>-<method>-<mode>``, with ``-wk`` for the Wk comfort measure and ``-lqg``
    for the sampled LQG controller."""
    return (f"{scenario}-{method}-{mode}" + ("-wk" if comfort == "wk" else "")
            + ("-lqg" if controller == "lqg" else ""))


def resolve_controller(kind: str | None, scenario: Scenario) -> str:
    """The controller a search designs: ``kind``, or (None) ``lqg`` on a scenario with
    ``[sensors]`` and ``state`` otherwise.

    Raises
    ------
    ParameterError
        An unknown kind, ``lqg`` on a scenario without ``[sensors]`` or with operating
        conditions (the sampled loop is measured on the nominal plant only).
    """
    if kind is None:
        kind = "lqg" if scenario.sensors is not None else "state"
    if kind not in CONTROLLERS:
        raise ParameterError(f"--controller: unknown value {kind!r} "
                             f"(known: {', '.join(CONTROLLERS)})")
    if kind == "lqg" and scenario.sensors is None:
        raise ParameterError(f"--controller lqg needs a scenario with a [sensors] block; "
                             f"{scenario.name} has none (see docs/sensors.md)")
    return kind


def _whole(name: str, value: Any, least: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise ParameterError(f"--{name} must be a whole number >= {least}, got {value!r}")


MAX_JOBS = max(4, min(64, 4 * (os.cpu_count() or 1)))
"""The most worker processes one command starts: four per processor, at most 64 (each
worker holds some 140 MB; twelve took 1.7 GB, and a CPU-bound worker beyond the processors
only waits for one)."""


@dataclass(frozen=True)
class SearchConfig:
    """Everything a worker needs (picklable, for worker processes)."""

    scenario: Scenario
    method: str = "adm"
    mode: str = "pareto"
    comfort: str = "raw"
    study_name: str = ""
    storage: str = DEFAULT_STORAGE
    seed: int = 0
    jobs: int = 1
    sampler: str = "auto"
    timeout: float | None = None
    """Seconds after which no new trial is started."""
    trials: int = 200
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Search box of a weight by name; absent: the scenario's ``[search]`` box, else
    :data:`DEFAULT_BOUNDS`."""
    refine: bool = True
    """Spend the last trials on local refinement (:mod:`halfcar_tune.study.engine.refine`)."""
    gain_refine: bool = True
    """With :attr:`refine`: one refinement moves the best design's gain itself (of an LQG
    study, its regulator's gain; :mod:`halfcar_tune.study.engine.gain_refine`); off, every
    design is one of the ten Bryson weights."""
    verify: bool = True
    """Verify the front in time domain after the search, so that only designs that pass are
    offered (:mod:`halfcar_tune.study.verification.front`; pareto mode, nominal scenarios,
    state feedback)."""
    controller: str | None = None
    """:data:`CONTROLLERS`; None: :func:`resolve_controller` (``lqg`` on a scenario with
    ``[sensors]``), resolved at construction."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "controller", resolve_controller(self.controller,
                                                                  self.scenario))
        for name, value, options in (("method", self.method, METHODS),
                                     ("mode", self.mode, MODES),
                                     ("comfort", self.comfort, COMFORTS),
                                     ("sampler", self.sampler, SAMPLERS)):
            if value not in options:
                raise ParameterError(f"--{name}: unknown value {value!r} "
                                     f"(known: {', '.join(options)})")
        if self.controller == "lqg":
            # refused before a study is made: below twice the loop's frequency no sampled
            # design exists, and every trial would fail
            from halfcar_tune.compute.evaluate import prepare
            from halfcar_tune.compute.lqg import check_sample_rate, kalman_filter
            from halfcar_tune.errors import EvaluationError
            from halfcar_tune.study.problem.objectives import sampled_plant

            sensors = self.scenario.sensors
            assert sensors is not None
            plant = prepare(self.scenario)
            check_sample_rate(plant, sensors.sample_rate, self.method)
            try:  # the filter does not depend on the weights: without it every trial fails
                kalman_filter(sampled_plant(plant, self.comfort == "wk"))
            except EvaluationError as exc:
                raise ParameterError(f"sensors.sample_rate {sensors.sample_rate:g} Hz: no "
                                     f"steady-state Kalman filter of these sensors exists at "
                                     f"this rate ({' '.join(str(exc).split())[:160]})") from None
        _whole("trials", self.trials, 1)
        _whole("jobs", self.jobs, 1)
        if self.jobs > MAX_JOBS:
            raise ParameterError(f"--jobs {self.jobs}: at most {MAX_JOBS} worker processes "
                                 f"on this machine ({os.cpu_count()} processors, four each, "
                                 "64 at most)")
        _whole("seed", self.seed, 0)
        if self.timeout is not None and not (self.timeout > 0):
            raise ParameterError(f"--timeout must be positive, got {self.timeout!r}")
        if not isinstance(self.study_name, str) or not self.study_name.strip():
            raise ParameterError("--study-name must not be empty")

    @property
    def controller_kind(self) -> str:
        """The resolved :attr:`controller` (``state`` or ``lqg``)."""
        return self.controller or "state"

    @property
    def directions(self) -> list[StudyDirection]:
        return [StudyDirection.MINIMIZE] * (3 if self.mode == "pareto" else 1)

    @property
    def metric_names(self) -> list[str]:
        """Names of the objectives, as the dashboard shows them."""
        return ["comfort", "handling", "force"] if self.mode == "pareto" else ["score"]

    @property
    def distributions(self) -> dict[str, BaseDistribution]:
        out: dict[str, BaseDistribution] = {}
        box = {name: (lo, hi) for name, lo, hi in self.scenario.search_bounds}
        for name in TABLE3_VARIABLES:
            lo, hi = self.bounds.get(name, box.get(name, DEFAULT_BOUNDS))
            out[f"w_{name}"] = FloatDistribution(lo, hi, log=True)
        return out

    def study_attrs(self) -> dict[str, Any]:
        """What a study remembers of the search that made it (checked on resume)."""
        return {"scenario": self.scenario.name, "scenario_source": self.scenario.source,
                "scenario_description": self.scenario.description,
                "limits_preset": self.scenario.limits_preset,
                "method": self.method, "mode": self.mode, "comfort": self.comfort}


def resolve_sampler(kind: str, mode: str) -> str:
    """``auto`` is NSGA-II for the three-objective Pareto search and TPE for the penalty score.

    Measured on the default scenario, 200 trials with the warm start: NSGA-II (population
    50, SBX crossover) reached a best feasible comfort of 0.10 to 0.17 of Table 5's over eight
    seeds, multivariate TPE 0.37 to 0.57 (it crowds around the warm start); in penalty mode
    multivariate TPE with 64 candidates per draw reached 0.08 to 0.10 (24 candidates: up to
    0.14) and NSGA-II 0.11 to 0.21.
    """
    if kind != "auto":
        return kind
    return "nsga2" if mode == "pareto" else "tpe"


def make_sampler(kind: str, seed: int, mode: str) -> optuna.samplers.BaseSampler:
    """The sampler ``kind`` (after :func:`resolve_sampler`), seeded."""
    kind = resolve_sampler(kind, mode)
    if kind == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, n_ei_candidates=64)
    if kind == "nsga2":
        from optuna.samplers.nsgaii import SBXCrossover

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.NSGAIISampler(seed=seed, population_size=50,
                                                 crossover=SBXCrossover())
    if kind == "qmc":  # scrambled Sobol points: quasi-random, evenly spread
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.QMCSampler(qmc_type="sobol", scramble=True, seed=seed)
    return optuna.samplers.RandomSampler(seed=seed)


SCENARIO_WEIGHTS = "paper Table 5"
"""The warm-start label of the trial of the scenario's own weights (the first of every
study)."""


def warm_start(weights: Weights, dists: dict[str, BaseDistribution]
               ) -> list[tuple[dict[str, float], str]]:
    """The first trials of every study: the scenario's (Table 5) weights, then its 20
    one-at-a-time neighbours (each weight times 3 and divided by 3), clipped to the bounds.

    The neighbours measure the sensitivity of every objective to every weight around the
    engineer's design, which is where a design dominating it is to be found; a global
    sampler alone rarely lands there in 200 trials. Each is labelled; a study holds each
    label once.
    """
    base = weights.as_dict()

    def clip(name: str, v: float) -> float:
        d = dists[f"w_{name}"]
        assert isinstance(d, FloatDistribution)
        return float(min(max(v, d.low), d.high))

    first = {f"w_{n}": clip(n, base[n]) for n in TABLE3_VARIABLES}
    out = [(first, SCENARIO_WEIGHTS)]
    for n in TABLE3_VARIABLES:
        for factor, label in ((3.0, "x3"), (1 / 3, "/3")):
            p = dict(first)
            p[f"w_{n}"] = clip(n, base[n] * factor)
            out.append((p, f"Table 5 with w_{n} {label}"))
    return out


def worker_seed(seed: int, slot: int, stored: int) -> int:
    """The sampler seed of the worker holding ``slot`` (numbered per study, one per worker
    start) that found ``stored`` trials in the study when it started."""
    return int(np.random.SeedSequence([seed, slot, stored]).generate_state(1)[0])
