"""The weight search: :func:`tune` runs workers on a stored Optuna study and supervises them.

With one job the worker runs in this process. With several, each worker is a ``spawn``\\ ed
process (a fresh interpreter: no database connection or SQLite lock state crosses a
``fork``), which

* dies with its parent: on Linux ``prctl(PR_SET_PDEATHSIG, SIGTERM)``, elsewhere (and as a
  second line) a parent-pid check before every trial; either way it finishes the trial it is
  writing and exits, so a ``kill -9`` of the parent leaves no orphan writing to the study;
* stops after its running trial on SIGINT or SIGTERM, and the parent forwards both signals,
  so Ctrl-C in the terminal and ``kill -INT <parent>`` alike stop every worker.

See :mod:`halfcar_tune.study.engine.worker` for what one worker does and why every trial it writes
is whole.
"""

from __future__ import annotations

import ctypes
import math
import multiprocessing as mp
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from halfcar_tune.errors import HalfcarError, StudyError
from halfcar_tune.model.scenario import Scenario, load_scenario
from halfcar_tune.study.engine.worker import (
    FAIL_RATIO,
    FAIL_STREAK,
    StopFlag,
    Worker,
    commonest_fail_reason,
)
from halfcar_tune.study.problem.config import (
    SearchConfig,
    default_study_name,
    resolve_controller,
)
from halfcar_tune.study.problem.front import FrontQuality
from halfcar_tune.study.store.opening import open_or_create_study
from halfcar_tune.study.store.optuna_adapter import TrialCursor
from halfcar_tune.study.store.storage import DEFAULT_STORAGE, StorageSpec
from halfcar_tune.study.verification.front import FrontVerification

__all__ = ["NO_VERIFY_ENV", "Progress", "TuneResult", "search", "tune"]

NO_VERIFY_ENV = "HALFCAR_NO_VERIFY"
"""Environment variable: set (non-empty), :func:`search` skips the time-domain verification of
the front even when ``config.verify`` asks for it, and says so (:attr:`TuneResult.unverified`,
a ``not verified in time domain`` line of the run's tally). The test suite sets it
(``tests/conftest.py``) so that tests of a run's mechanics do not spend their time simulating
fronts, as ``HALFCAR_NO_BOUND`` spares them the LMI bound; the tests of the verification
remove it (docs/verification.md)."""

_EXIT_FAILURES = 3
"""Exit status of a worker process that gave up because no design could be computed."""
_EXIT_STOPPED = 4
"""Exit status of a worker process stopped by a signal (or its parent's death)."""
_EXIT_TIMEOUT = 5
"""Exit status of a worker process stopped by the timeout."""
_PR_SET_PDEATHSIG = 1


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


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` did."""

    study: optuna.Study
    """The stored study (every trial of every run on it)."""
    interrupted: bool
    """Stopped by SIGINT or SIGTERM (of this process or of its workers) before the study was
    full: rerun to continue."""
    timed_out: bool = False
    """Stopped by ``timeout`` before the study was full: rerun to continue."""
    quality: FrontQuality | None = None
    """Hypervolume and effort of the study's search."""
    verification: FrontVerification | None = None
    """The time-domain verification of the front (None: not run; see
    :func:`~halfcar_tune.study.verification.front.verify_front`)."""
    unverified: str | None = None
    """Why the front of a run that was not interrupted was not verified in time domain:
    ``verify`` turned off, :data:`NO_VERIFY_ENV` set, penalty mode, or a scenario with
    operating conditions (the verification checks the Pareto front of a nominal scenario
    only); None otherwise. The run's tally says so."""
    complete: int = 0
    """Complete trials the study holds at the end."""
    trials: int = 0
    """Complete trials asked for (``trials`` of :func:`tune`)."""

    @property
    def full(self) -> bool:
        """Whether the study holds the complete trials asked for."""
        return self.complete >= self.trials


def _failure_error(study: optuna.Study, trials: int) -> StudyError:
    reason, n, total = commonest_fail_reason(study.get_trials(deepcopy=False))
    return StudyError(
        f"no design could be computed: {total} trials failed (a worker stops after "
        f"{FAIL_STREAK} in a row or {trials * FAIL_RATIO} in all); commonest reason "
        f"({n} of {total}): {reason}")


def _die_with_parent(parent_pid: int) -> None:
    """Ask the kernel for SIGTERM when the parent dies (Linux), and check it is alive."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:
        raise SystemExit(0)


def _worker_main(config: SearchConfig, index: int, parent_pid: int,
                 errors: Any) -> None:
    """Body of a worker process."""
    stop = StopFlag(parent_pid=parent_pid)
    signal.signal(signal.SIGINT, stop.set)
    signal.signal(signal.SIGTERM, stop.set)
    _die_with_parent(parent_pid)
    try:
        outcome = Worker(config, index, stop).run()
    except HalfcarError as exc:
        errors.put(" ".join(str(exc).split()))
        raise SystemExit(2) from None
    if outcome.reason == "failures":
        raise SystemExit(_EXIT_FAILURES)
    if outcome.reason == "stopped":
        raise SystemExit(_EXIT_STOPPED)
    if outcome.reason == "timeout":
        raise SystemExit(_EXIT_TIMEOUT)


@contextmanager
def _safe_child_path() -> Iterator[None]:
    """Start child interpreters (the workers and multiprocessing's resource tracker) with
    ``sys.path`` free of the working folder while the block runs.

    A spawned child starts as ``python -c ...``, which puts the working folder first on
    ``sys.path`` and imports ``struct``, ``socket``, ``signal``, ``pickle``, ``threading``
    and others before it reads the parent's path: a ``struct.py`` in the folder would run in
    every worker. ``PYTHONSAFEPATH=1`` (Python 3.11's ``-P``) keeps it off; an interpreter
    run with ``-E`` ignores that variable, so then the children get ``-P`` itself. The child
    then takes the parent's own ``sys.path`` (which holds the working folder only if the
    parent's does, as with ``python -m``).
    """
    import multiprocessing.util as mp_util

    saved = os.environ.get("PYTHONSAFEPATH")
    os.environ["PYTHONSAFEPATH"] = "1"
    flags = mp_util._args_from_interpreter_flags  # type: ignore[attr-defined]
    if sys.flags.ignore_environment and not sys.flags.safe_path:
        def with_safe_path() -> list[str]:
            return [*flags(), "-P"]

        mp_util._args_from_interpreter_flags = with_safe_path  # type: ignore[attr-defined]
    try:
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()  # started here, not at the first semaphore
        yield
    finally:
        mp_util._args_from_interpreter_flags = flags  # type: ignore[attr-defined]
        if saved is None:
            os.environ.pop("PYTHONSAFEPATH", None)
        else:
            os.environ["PYTHONSAFEPATH"] = saved


@contextmanager
def _signals(stop: StopFlag, forward: Callable[[int], None]) -> Iterator[None]:
    """SIGINT and SIGTERM set ``stop`` (and are forwarded) while the block runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        stop.set()
        forward(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _run_processes(config: SearchConfig, study: optuna.Study, stop: StopFlag,
                   progress: Callable[[Progress], None] | None) -> set[str]:
    """Run ``config.jobs`` worker processes to their end; return how they ended early
    (``stopped``: a signal; ``timeout``), empty if every one ran to a full study."""
    ctx = mp.get_context("spawn")
    with _safe_child_path():
        errors = ctx.SimpleQueue()
    procs = [ctx.Process(target=_worker_main, args=(config, k, os.getpid(), errors),
                         name=f"halfcar-tune worker {k}") for k in range(config.jobs)]

    def forward(signum: int) -> None:
        for p in procs:
            if p.pid is not None and p.is_alive():
                try:
                    os.kill(p.pid, signum)
                except ProcessLookupError:
                    pass

    with _signals(stop, forward):
        with _safe_child_path():
            for p in procs:
                p.start()
        cursor, stats = TrialCursor(study), Progress()
        while any(p.is_alive() for p in procs):
            if progress is not None:  # only the trials written since the last look
                for t in cursor.new_finished():
                    stats.add(t)
                progress(stats)
            for p in procs:
                p.join(timeout=0.2)
    messages = []
    while not errors.empty():
        messages.append(errors.get())
    codes = [p.exitcode for p in procs]
    if messages:
        raise StudyError(messages[0])
    if _EXIT_FAILURES in codes:
        raise _failure_error(study, config.trials)
    ended = {"stopped" for c in codes if c == _EXIT_STOPPED}
    ended |= {"timeout" for c in codes if c == _EXIT_TIMEOUT}
    bad = [c for c in codes if c not in (0, None, _EXIT_STOPPED, _EXIT_TIMEOUT)]
    if bad and not stop:
        raise StudyError(f"{len(bad)} worker(s) failed (exit status {bad[0]})")
    return ended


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
    sampler: str = "auto",
    timeout: float | None = None,
    refine: bool = True,
    verify: bool = True,
    controller: str | None = None,
    progress: Callable[[Progress], None] | None = None,
    gain_refine: bool = True,
) -> TuneResult:
    """Search the Q, R, S weights on a stored study; the CLI's ``run`` with its defaults.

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
        Default: :func:`~halfcar_tune.study.problem.config.default_study_name`.
    storage : str
        Optuna storage URL (``sqlite:///...``, ``postgresql://...``, ``journal:...``).
    seed : int
        Seed of the samplers (a non-negative whole number; each worker derives its own).
    jobs : int
        Worker processes on the study.
    sampler : {"auto", "tpe", "nsga2", "random"}
        ``auto``: NSGA-II in pareto mode, multivariate TPE in penalty mode.
    timeout : float, optional
        Stop starting new trials after this many seconds [s].
    refine : bool
        Spend the last half of the trials (at most 100) on local refinement of the front
        (:mod:`halfcar_tune.study.engine.refine`).
    gain_refine : bool
        With ``refine`` and state feedback, one of those refinements moves the best design's
        gain itself and hands it back as its matched weighting
        (:mod:`halfcar_tune.study.engine.gain_refine`); off, every design is ten weights.
    verify : bool
        Verify the front in time domain after the search (state feedback only; see
        :func:`search`).
    controller : {"state", "lqg"}, optional
        The design of the weights: the continuous state-feedback gain, or the sampled LQG
        controller on the scenario's ``[sensors]``
        (:mod:`~halfcar_tune.study.problem.objectives`); default ``lqg`` on a scenario with
        ``[sensors]``, else ``state``.
    progress : callable, optional
        Called with a :class:`Progress` after each trial (one job) or every 0.2 s (several).

    Returns
    -------
    TuneResult
        The study, and whether a signal or the timeout stopped the search early.

    Raises
    ------
    StudyError
        The storage cannot be opened or written, the study was made with other options or on
        another model, or no design could be computed (the failure budget of
        :mod:`halfcar_tune.study.engine.worker`).
    """
    s = load_scenario(scenario)
    bounds = {name: (lo, hi) for name, lo, hi in s.search_bounds}
    kind = resolve_controller(controller, s)
    config = SearchConfig(
        scenario=s, method=method, mode=mode, comfort=comfort,
        study_name=study_name or default_study_name(s.name, method, mode, comfort, kind),
        storage=storage, seed=seed, jobs=jobs, sampler=sampler, timeout=timeout,
        trials=trials, bounds=bounds, refine=refine, verify=verify, controller=kind,
        gain_refine=gain_refine,
    )
    return search(config, progress=progress)


def search(config: SearchConfig, *, opened: tuple[optuna.Study, StorageSpec] | None = None,
           progress: Callable[[Progress], None] | None = None) -> TuneResult:
    """:func:`tune` on a configuration, on the study ``opened`` already by
    :func:`~halfcar_tune.study.store.opening.open_or_create_study` for ``config`` if given (the
    CLI opens it to check it before it starts, and opening an RDB storage costs some 0.3 s).

    The time-domain verification of the front (``config.verify``) runs in pareto mode on a
    nominal scenario, of the state-feedback gains or of the sampled LQG controllers (run as
    on the car: :mod:`halfcar_tune.compute.nonlinear_sampled`). The environment variable
    :data:`NO_VERIFY_ENV` skips it too (``unverified`` says why).

    Raises
    ------
    StudyError
        As :func:`tune`.
    """
    opened = opened or open_or_create_study(config)
    study = opened[0]
    trials, jobs = config.trials, config.jobs
    stop = StopFlag()
    ended: set[str] = set()
    if jobs == 1:
        stats = Progress.of(study)

        def cb(t: FrozenTrial, complete: int) -> None:
            stats.add(t)
            stats.complete = complete
            if progress is not None:
                progress(stats)

        with _signals(stop, lambda signum: None):
            outcome = Worker(config, 0, stop, opened).run(cb)
        if outcome.reason == "failures":
            raise _failure_error(study, trials)
        ended.add(outcome.reason)
    else:
        ended = _run_processes(config, study, stop, progress)
    final = Progress.of(study)
    if progress is not None:
        progress(final)
    short = final.complete < trials
    interrupted = short and (bool(stop) or "stopped" in ended)
    timed_out = short and not interrupted and "timeout" in ended
    if short and not (interrupted or timed_out):
        raise StudyError(f"the search ended with {final.complete} of {trials} complete trials "
                         "in the study and no signal or timeout to stop it (a worker ended "
                         "early); rerun the same command to continue")
    quality = FrontQuality.of(study)
    if quality.hypervolume is not None:
        study.set_user_attr("hypervolume", quality.hypervolume)
    checked, unverified = None, None
    if not interrupted and config.verify and config.mode != "pareto":
        unverified = (f"--mode {config.mode} (the time-domain verification checks the "
                      "Pareto front of --mode pareto only)")
    elif not interrupted and config.verify and config.scenario.conditions is not None:
        unverified = (f"scenario {config.scenario.name} has "
                      f"{len(config.scenario.conditions)} operating conditions (the "
                      "time-domain verification simulates one car; `halfcar-tune verify` "
                      "checks one design on one scenario)")
    elif not interrupted:
        if not config.verify:
            unverified = "verification turned off (--no-verify, verify=False)"
        elif os.environ.get(NO_VERIFY_ENV):
            unverified = f"{NO_VERIFY_ENV} is set"
        else:
            from halfcar_tune.compute.evaluate import prepare
            from halfcar_tune.study.verification.front import verify_front

            checked = verify_front(study, prepare(config.scenario), config.method,
                                   seed=config.seed, controller=config.controller_kind)
    return TuneResult(study, interrupted=interrupted, timed_out=timed_out, quality=quality,
                      complete=final.complete, trials=trials, verification=checked,
                      unverified=unverified)
