"""The weight search: an Optuna study over the ten Table 5 weights, stored safely.

How a worker runs (one process per ``--jobs``):

1. It samples from a private in-memory mirror of the study (fast: no database round trip per
   parameter), seeded from ``(seed, worker, trials already stored)``.
2. It designs and evaluates the weights (about 0.5 ms), sets the ten constraints with
   ``trial.set_constraint`` and tells the mirror.
3. Under the study's :class:`~halfcar_tune.study.storage.BudgetLock` it counts the complete
   trials in the shared storage, copies any new ones (other workers') into its mirror, and
   writes its finished trial, params, values, constraints and attributes, in one transaction.
   A complete trial that would exceed ``--trials`` is not written, and the worker stops.

So the shared study only ever holds finished trials, each written atomically: a ``kill -9``
at any moment leaves the complete trials intact and nothing RUNNING behind, and rerunning the
same command tops the study up to exactly ``--trials`` complete trials. (The one parameter set
a killed worker was evaluating is lost with it; it was never a trial of the study.) Should a
study contain RUNNING trials from other tools, a start-up sweep marks those older than the
grace period failed and queues their parameters again.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import signal
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.distributions import BaseDistribution, FloatDistribution
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.errors import HalfcarError, ParameterError, StudyError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Scenario, Weights, load_scenario
from halfcar_tune.study.objectives import measure
from halfcar_tune.study.storage import DEFAULT_STORAGE, BudgetLock, StorageSpec, parse_storage

__all__ = [
    "DEFAULT_BOUNDS",
    "MODES",
    "SAMPLERS",
    "SearchConfig",
    "default_study_name",
    "load_existing_study",
    "study_scenario",
    "tune",
]

MODES = ("pareto", "penalty")
SAMPLERS = ("auto", "tpe", "nsga2", "random")
COMFORTS = ("raw", "wk")
DEFAULT_BOUNDS = (1e-3, 1e3)
STALE_RUNNING_GRACE = 300.0
"""Seconds after which a RUNNING trial written by another tool is swept at start-up."""


def default_study_name(scenario: str, method: str, mode: str, comfort: str = "raw") -> str:
    """``<scenario>-<method>-<mode>``, with ``-wk`` for the Wk comfort measure."""
    return f"{scenario}-{method}-{mode}" + ("-wk" if comfort == "wk" else "")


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
    trials: int = 200
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, value, options in (("method", self.method, ("cm", "adm")),
                                     ("mode", self.mode, MODES),
                                     ("comfort", self.comfort, COMFORTS),
                                     ("sampler", self.sampler, SAMPLERS)):
            if value not in options:
                raise ParameterError(f"--{name}: unknown value {value!r} "
                                     f"(known: {', '.join(options)})")
        if not isinstance(self.trials, int) or self.trials < 1:
            raise ParameterError(f"--trials must be a whole number >= 1, got {self.trials!r}")
        if not isinstance(self.jobs, int) or self.jobs < 1:
            raise ParameterError(f"--jobs must be a whole number >= 1, got {self.jobs!r}")
        if self.timeout is not None and not (self.timeout > 0):
            raise ParameterError(f"--timeout must be positive, got {self.timeout!r}")

    @property
    def directions(self) -> list[StudyDirection]:
        return [StudyDirection.MINIMIZE] * (3 if self.mode == "pareto" else 1)

    @property
    def distributions(self) -> dict[str, BaseDistribution]:
        out: dict[str, BaseDistribution] = {}
        for name in TABLE3_VARIABLES:
            lo, hi = self.bounds.get(name, DEFAULT_BOUNDS)
            out[f"w_{name}"] = FloatDistribution(lo, hi, log=True)
        return out

    def study_attrs(self) -> dict[str, Any]:
        """What a study remembers of the search that made it (checked on resume)."""
        return {"scenario": self.scenario.name, "scenario_source": self.scenario.source,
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


def _make_sampler(kind: str, seed: int, mode: str) -> optuna.samplers.BaseSampler:
    kind = resolve_sampler(kind, mode)
    if kind == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, n_ei_candidates=64)
    if kind == "nsga2":
        import warnings

        from optuna.samplers.nsgaii import SBXCrossover

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.NSGAIISampler(seed=seed, population_size=50,
                                                 crossover=SBXCrossover())
    return optuna.samplers.RandomSampler(seed=seed)


def warm_start(weights: Weights, dists: dict[str, BaseDistribution]
               ) -> list[tuple[dict[str, float], str]]:
    """The first trials of every study: the scenario's (Table 5) weights, then its 20
    one-at-a-time neighbours (each weight times 3 and divided by 3), clipped to the bounds.

    The neighbours measure the sensitivity of every objective to every weight around the
    engineer's design, which is where a design dominating it is to be found; a global
    sampler alone rarely lands there in 200 trials.
    """
    base = weights.as_dict()

    def clip(name: str, v: float) -> float:
        d = dists[f"w_{name}"]
        assert isinstance(d, FloatDistribution)
        return float(min(max(v, d.low), d.high))

    first = {f"w_{n}": clip(n, base[n]) for n in TABLE3_VARIABLES}
    out = [(first, "paper Table 5")]
    for n in TABLE3_VARIABLES:
        for factor, label in ((3.0, "x3"), (1 / 3, "/3")):
            p = dict(first)
            p[f"w_{n}"] = clip(n, base[n] * factor)
            out.append((p, f"Table 5 with w_{n} {label}"))
    return out


def _worker_seed(seed: int, worker: int, stored: int) -> int:
    return int(np.random.SeedSequence([seed, worker, stored]).generate_state(1)[0])


def open_or_create_study(config: SearchConfig) -> tuple[optuna.Study, StorageSpec]:
    """Open the study (creating it if new), checking it matches ``config``."""
    spec = parse_storage(config.storage)
    storage = spec.open()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = optuna.create_study(storage=storage, study_name=config.study_name,
                                    directions=config.directions, load_if_exists=True)
    except Exception as exc:  # server errors while creating
        raise StudyError(f"cannot open study {config.study_name!r}: "
                         f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                         ) from None
    attrs = study.user_attrs
    if not attrs:
        for k, v in config.study_attrs().items():
            study.set_user_attr(k, v)
    else:
        want = config.study_attrs()
        for k in ("scenario", "method", "mode", "comfort"):
            if attrs.get(k) != want[k]:
                raise StudyError(
                    f"study {config.study_name!r} was made with {k}={attrs.get(k)!r}, not "
                    f"{want[k]!r}: choose another --study-name or the study's own options"
                )
    if len(study.directions) != len(config.directions):
        raise StudyError(f"study {config.study_name!r} has {len(study.directions)} objectives, "
                         f"mode {config.mode!r} needs {len(config.directions)}")
    return study, spec


def study_scenario(study: optuna.Study) -> str:
    """The scenario a study was made with: its file if it still exists here, else its name."""
    source = study.user_attrs.get("scenario_source")
    if source and Path(source).is_file():
        return str(source)
    return str(study.user_attrs.get("scenario", "paper"))


def load_existing_study(study_name: str, storage: str) -> optuna.Study:
    """Load a study that must exist; raise :class:`StudyError` otherwise."""
    spec = parse_storage(storage)
    if spec.path is not None and not spec.path.exists():
        raise StudyError(f"no study {study_name!r}: storage file {spec.path} does not exist")
    st = spec.open()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    names = [s.study_name for s in optuna.get_all_study_summaries(storage=st)]
    if study_name not in names:
        known = ", ".join(names) if names else "none"
        raise StudyError(f"no study {study_name!r} in {storage} (studies there: {known})")
    return optuna.load_study(study_name=study_name, storage=st)


def _sweep_stale(study: optuna.Study, grace: float = STALE_RUNNING_GRACE
                 ) -> list[dict[str, Any]]:
    """Fail RUNNING trials started more than ``grace`` seconds ago; return their params,
    to be queued again in the caller's mirror."""
    now = time.time()
    params = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        start = t.datetime_start.timestamp() if t.datetime_start else 0.0
        if now - start < grace:
            continue
        try:
            study._storage.set_trial_user_attr(t._trial_id, "fail_reason",
                                               "stale RUNNING trial swept at start-up")
            study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        except Exception:  # finished meanwhile
            continue
        params.append(dict(t.params))
    return params


_STOP = False


def _request_stop(signum: int, frame: Any) -> None:
    global _STOP
    _STOP = True


@dataclass
class _WorkerState:
    mirrored: set[int] = field(default_factory=set)
    complete: int = 0


def _sync(mirror: optuna.Study, trials: list[FrozenTrial], state: _WorkerState) -> None:
    """Copy finished shared trials this mirror has not seen into it."""
    new = [t for t in trials if t._trial_id not in state.mirrored and t.state.is_finished()]
    for t in new:
        state.mirrored.add(t._trial_id)
        mirror.add_trial(t)


def run_worker(config: SearchConfig, worker: int,
               on_trial: Callable[[FrozenTrial, int], None] | None = None,
               opened: tuple[optuna.Study, StorageSpec] | None = None) -> int:
    """Run trials until the study holds ``config.trials`` complete ones; return how many
    trials this worker wrote. ``opened``: the study, if this process has it open already."""
    study, spec = opened or open_or_create_study(config)
    lock = BudgetLock(spec, config.study_name)
    plant = prepare(config.scenario)
    dists = config.distributions
    requeue: list[dict[str, Any]] = []
    with lock:
        if worker == 0:
            requeue = _sweep_stale(study)
        shared = study.get_trials(deepcopy=False)
    seed = _worker_seed(config.seed, worker, len(shared))
    mirror = optuna.create_study(directions=config.directions,
                                 sampler=_make_sampler(config.sampler, seed, config.mode))
    state = _WorkerState()
    _sync(mirror, shared, state)
    for params in requeue:
        mirror.enqueue_trial(params, user_attrs={"requeued": "swept RUNNING trial"})
    if worker == 0:
        done = [t.params for t in shared]
        for params, label in warm_start(plant.scenario.weights, dists):
            if params not in done:  # a resumed study keeps the seeds it already ran
                mirror.enqueue_trial(params, user_attrs={"warm_start": label})
    state.complete = sum(t.state == TrialState.COMPLETE for t in shared)
    deadline = None if config.timeout is None else time.monotonic() + config.timeout
    written = 0
    worker_id = f"{socket.gethostname()}:{os.getpid()}:{worker}"
    while not _STOP and state.complete < config.trials:
        if deadline is not None and time.monotonic() > deadline:
            break
        trial = mirror.ask(dists)
        trial.set_user_attr("worker", worker_id)
        w = Weights(**{name: trial.params[f"w_{name}"] for name in TABLE3_VARIABLES})
        try:
            m = measure(plant, config.method, w, comfort=config.comfort)
            values = m.values(config.mode)
            if not all(math.isfinite(v) for v in values):
                raise HalfcarError("objective is not finite")
        except HalfcarError as exc:
            trial.set_user_attr("fail_reason", " ".join(str(exc).split()))
            frozen = mirror.tell(trial, state=TrialState.FAIL)
        else:
            for name, c in m.constraints.items():
                trial.set_constraint(name, c)
            trial.set_user_attr("x90", m.x90)
            trial.set_user_attr("spectral_abscissa", m.spectral_abscissa)
            if config.mode == "penalty":
                trial.set_user_attr("objectives", {"comfort": m.comfort,
                                                   "handling": m.handling, "force": m.force})
            frozen = mirror.tell(trial, values)
        with lock:
            shared = study.get_trials(deepcopy=False)
            _sync(mirror, shared, state)
            state.complete = sum(t.state == TrialState.COMPLETE for t in shared)
            if frozen.state == TrialState.COMPLETE and state.complete >= config.trials:
                break
            tid = study._storage.create_new_trial(study._study_id, template_trial=frozen)
            state.mirrored.add(tid)
            written += 1
            if frozen.state == TrialState.COMPLETE:
                state.complete += 1
        if on_trial is not None:
            on_trial(frozen, state.complete)
    lock.close()
    return written


def _worker_main(config: SearchConfig, worker: int) -> None:
    signal.signal(signal.SIGINT, _request_stop)
    signal.signal(signal.SIGTERM, _request_stop)
    try:
        run_worker(config, worker)
    except HalfcarError as exc:
        os.write(2, f"halfcar-tune: worker {worker}: {exc}\n".encode())
        raise SystemExit(2) from None


def tune(
    trials: int = 200,
    scenario: str | Scenario = "paper",
    *,
    method: str = "adm",
    mode: str = "pareto",
    comfort: str = "raw",
    study_name: str | None = None,
    storage: str = DEFAULT_STORAGE,
    seed: int = 0,
    jobs: int = 1,
    sampler: str = "tpe",
    timeout: float | None = None,
    progress: Callable[[Progress], None] | None = None,
) -> optuna.Study:
    """Search the Q, R, S weights; return the (stored) study.

    Parameters
    ----------
    trials : int
        Complete trials the study must hold at the end (rerunning tops up to this).
    scenario : str or Scenario
        Scenario name, path or object.
    method : {"adm", "cm"}
        Design method.
    mode : {"pareto", "penalty"}
        Three objectives (comfort, handling, force) or one penalised comfort score.
    comfort : {"raw", "wk"}
        Passenger-acceleration measure: plain or ISO 2631-1 Wk-weighted.
    study_name : str, optional
        Default: :func:`default_study_name`.
    storage : str
        Optuna storage URL (``sqlite:///...``, ``postgresql://...``, ``journal:...``).
    seed : int
        Seed of the sampler (worker ``k`` derives its own from it).
    jobs : int
        Worker processes on the study.
    sampler : {"tpe", "nsga2", "random"}
        Optuna sampler.
    timeout : float, optional
        Stop starting new trials after this many seconds.
    progress : callable, optional
        Called with a :class:`Progress` after each trial (one job) or every 0.2 s (several).
    """
    s = load_scenario(scenario)
    bounds = {name: (lo, hi) for name, lo, hi in s.search_bounds}
    config = SearchConfig(
        scenario=s, method=method, mode=mode, comfort=comfort,
        study_name=study_name or default_study_name(s.name, method, mode, comfort),
        storage=storage, seed=seed, jobs=jobs, sampler=sampler, timeout=timeout,
        trials=trials, bounds=bounds,
    )
    opened = open_or_create_study(config)
    study = opened[0]
    global _STOP
    _STOP = False
    previous = signal.signal(signal.SIGINT, _request_stop)
    stats = Progress()
    for t in study.get_trials(deepcopy=False):
        stats.add(t)
    try:
        if jobs == 1:
            def cb(t: FrozenTrial, complete: int) -> None:
                stats.add(t)
                stats.complete = complete
                if progress is not None:
                    progress(stats)

            run_worker(config, 0, cb, opened)
        else:
            ctx = mp.get_context("fork")
            procs = [ctx.Process(target=_worker_main, args=(config, k), daemon=False)
                     for k in range(jobs)]
            for p in procs:
                p.start()
            while any(p.is_alive() for p in procs):
                if progress is not None:
                    progress(Progress.of(study))
                for p in procs:
                    p.join(timeout=0.2)
            bad = [p.exitcode for p in procs if p.exitcode not in (0, None)]
            if bad and not _STOP:
                raise StudyError(f"{len(bad)} worker(s) failed (exit status {bad[0]})")
    finally:
        signal.signal(signal.SIGINT, previous)
    if progress is not None:
        progress(Progress.of(study))
    return study


@dataclass
class Progress:
    """Counts for the progress bar."""

    complete: int = 0
    feasible: int = 0
    best_comfort: float = math.inf
    """Best comfort among feasible trials."""

    def add(self, t: FrozenTrial) -> None:
        if t.state != TrialState.COMPLETE:
            return
        self.complete += 1
        c = t.constraints
        if c and all(v <= 0 for v in c.values()):
            self.feasible += 1
            comfort = (t.values[0] if len(t.values) == 3
                       else t.user_attrs.get("objectives", {}).get("comfort", math.inf))
            self.best_comfort = min(self.best_comfort, comfort)

    @classmethod
    def of(cls, study: optuna.Study) -> Progress:
        p = cls()
        for t in study.get_trials(deepcopy=False):
            p.add(t)
        return p


def interrupted() -> bool:
    """Whether the last :func:`tune` was stopped by Ctrl-C."""
    return _STOP
