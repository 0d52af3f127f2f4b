"""One search worker: its in-memory mirror of the study, its budget lock and its loop.

How a worker runs (one per ``--jobs``, in its own process when there are several):

1. It samples from a private in-memory mirror of the study (fast: no database round trip per
   parameter), seeded from ``(seed, slot, trials stored at its start)``, where the slot is a
   number the study hands out once per worker start, so that no two workers (of one command
   or of two) draw alike.
2. It designs and evaluates the weights (about 0.3 ms), sets the ten constraints with
   ``trial.set_constraint`` and tells the mirror.
3. It keeps its finished trials in a batch and writes the batch when it is
   :data:`BATCH_SECONDS` old (or :data:`BATCH_LOCK_SHARE` times the last write, where writing
   is slow) or holds :data:`BATCH_TRIALS` trials (and at once for a refined trial, at the end
   of its budget, and before it stops): under the study's
   :class:`~halfcar_tune.study.store.storage.BudgetLock` it reads the trials other workers wrote
   since its last look (:class:`~halfcar_tune.study.store.optuna_adapter.TrialCursor`, only newer
   trials), copies them into its mirror, counts the complete ones, and writes its batch in
   one transaction (one journal append). Complete trials beyond ``--trials`` are dropped, and
   the worker stops; a warm-start trial another worker has written already is not written
   twice.

So the shared study only ever holds finished trials, each batch written atomically: a
``kill -9`` at any moment loses at most the unwritten batch (at most :data:`BATCH_TRIALS`
trials, and at most :data:`BATCH_SECONDS` of search, or eight writes' time on a slow
server, plus the trial in hand), leaves the complete trials
intact and nothing RUNNING behind, and rerunning the same command tops the study up to exactly
``--trials`` complete trials. Should a study contain RUNNING trials from other tools, a
start-up sweep marks those older than :data:`STALE_RUNNING_GRACE` failed and queues their
parameters again.

A worker gives up when no design can be computed: after :data:`FAIL_STREAK` failed trials in
a row, or when the study holds more than :data:`FAIL_RATIO` times ``--trials`` failed ones.
"""

from __future__ import annotations

import math
import os
import socket
import time
import uuid
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import sqlalchemy.exc
from optuna.distributions import FloatDistribution
from optuna.trial import FrozenTrial, TrialState

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.errors import HalfcarError, StudyError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.engine.gain_refine import (
    STATE_ROUNDS,
    quick_gain,
    run_gain_task,
    run_screened_gain_task,
    screen_weights,
)
from halfcar_tune.study.engine.refine import (
    GAIN,
    STATE_GAIN_STARTS,
    RefineTask,
    plan_tasks,
    refine_budget,
    run_task,
    scenario_weights_trial,
)
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.problem.config import SearchConfig, make_sampler, warm_start, worker_seed
from halfcar_tune.study.problem.design_spec import DESIGN_GAIN, gain_record_spec, is_gain_trial
from halfcar_tune.study.problem.front import is_feasible, pareto_mask
from halfcar_tune.study.store.opening import open_or_create_study
from halfcar_tune.study.store.optuna_adapter import (
    TrialCursor,
    fail_running_trial,
    trial_id,
    write_finished_trials,
)
from halfcar_tune.study.store.storage import BudgetLock, StorageSpec, first_line, root_cause

__all__ = [
    "BATCH_LOCK_SHARE",
    "BATCH_SECONDS",
    "BATCH_TRIALS",
    "FAIL_RATIO",
    "FAIL_STREAK",
    "STALE_RUNNING_GRACE",
    "StopFlag",
    "Worker",
    "WorkerOutcome",
    "commonest_fail_reason",
]

STALE_RUNNING_GRACE = 300.0
"""Seconds after which a RUNNING trial written by another tool is swept at start-up."""
FAIL_STREAK = 50
"""A worker stops after this many failed trials in a row."""
FAIL_RATIO = 10
"""A worker stops when the study holds more than this many failed trials per ``--trials``."""
BATCH_SECONDS = 0.05
"""A worker writes its finished trials at least this often [s] ..."""
BATCH_TRIALS = 64
"""... and at most this many at a time."""
BATCH_LOCK_SHARE = 8
"""... and, where writing is slow (a server's commit waits for its disk), no more often than
every this many times its last write took under the budget lock, so that several workers
do not queue for the lock: on SQLite a write takes a few milliseconds (the 50 ms rule
decides), on PostgreSQL some 30 ms (batches of about 64)."""
CLAIM_TTL = 120.0
"""The lease of a refinement claim [s]: a claim older than this lapses (a claim made on this
machine lapses as soon as its process is gone)."""
CLAIM_CLOCK_SKEW = 10.0
"""A claim dated more than this many seconds ahead of this machine's clock is ignored [s]
(a clock error or a tampered study; taken as live it would block its task for good)."""


def _machine_identity() -> str | None:
    """What makes a process id meaningful: this boot of this kernel and this process-id
    namespace (Linux: the random boot id and the pid namespace's inode), or None elsewhere.

    A host name is not unique (two machines, or two containers, may share one), so a claim
    is only judged by its pid where this identity matches.
    """
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        namespace = os.readlink("/proc/self/ns/pid")
    except OSError:
        return None
    return f"{boot}/{namespace}" if boot else None


MACHINE = _machine_identity()
"""This process's :func:`_machine_identity`."""


@dataclass
class StopFlag:
    """Set by a signal handler (or by the parent's death); read by the worker loop."""

    parent_pid: int | None = None
    """If given, the worker also stops once its parent process is gone."""
    requested: bool = False

    def set(self, *_: Any) -> None:
        self.requested = True

    def __bool__(self) -> bool:
        if not self.requested and self.parent_pid is not None and os.getppid() != self.parent_pid:
            self.requested = True
        return self.requested


@dataclass(frozen=True)
class WorkerOutcome:
    """How a worker ended."""

    written: int
    """Trials this worker wrote."""
    reason: str
    """``done`` (the study is full), ``stopped`` (signal or dead parent), ``timeout`` or
    ``failures`` (no design could be computed; see :func:`commonest_fail_reason`)."""


def commonest_fail_reason(trials: list[FrozenTrial]) -> tuple[str, int, int]:
    """The commonest ``fail_reason`` of the FAIL trials, its count and the FAIL count."""
    reasons = Counter(str(t.user_attrs.get("fail_reason", "unknown"))
                      for t in trials if t.state == TrialState.FAIL)
    if not reasons:
        return "unknown", 0, 0
    reason, n = reasons.most_common(1)[0]
    return reason, n, sum(reasons.values())


def sweep_stale(study: optuna.Study, grace: float = STALE_RUNNING_GRACE
                ) -> list[dict[str, Any]]:
    """Fail RUNNING trials started more than ``grace`` seconds ago; return their params,
    to be queued again in the caller's mirror."""
    now = time.time()
    params = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        start = t.datetime_start.timestamp() if t.datetime_start else 0.0
        if now - start >= grace and fail_running_trial(
                study, t, "stale RUNNING trial swept at start-up"):
            params.append(dict(t.params))
    return params


@dataclass
class _Shared:
    """What a worker knows of the shared study."""

    mirrored: set[int] = field(default_factory=set)
    complete: int = 0
    failed: int = 0
    warm_labels: set[str] = field(default_factory=set)


class Worker:
    """One worker on one study (see the module docstring).

    Parameters
    ----------
    config : SearchConfig
        The search.
    index : int
        The worker's number within its command (0 runs the start-up sweep; the first to
        start writes the warm start).
    stop : StopFlag
        Checked before every trial.
    opened : tuple, optional
        The study and its storage, if this process has them open already.
    """

    def __init__(self, config: SearchConfig, index: int, stop: StopFlag,
                 opened: tuple[optuna.Study, StorageSpec] | None = None) -> None:
        self.config = config
        self.index = index
        self.stop = stop
        self.study, self.spec = opened or open_or_create_study(config)
        self.lock = BudgetLock(self.spec, config.study_name)
        self.plant = prepare(config.scenario)
        self.dists = config.distributions
        self.screen: tuple[dict[str, float], ...] = ()
        """The random starts of a state feedback's screened gain task (drawn from the
        study's seed: every worker and every resume draws the same)."""
        self.quick_gain = quick_gain()
        """The quick gain refinement (:data:`~halfcar_tune.study.engine.gain_refine.
        QUICK_GAIN_ENV`): one start, one round, no screened task."""
        if config.controller_kind == "state" and config.gain_refine and not self.quick_gain:
            box = {name: (float(d.low), float(d.high)) for name, d in self.dists.items()
                   if isinstance(d, FloatDistribution)}
            self.screen = screen_weights(np.random.default_rng(config.seed), box=box)
        self.shared = _Shared()
        self.owner = uuid.uuid4().hex
        """Unique to this worker, across machines and runs (host names and pids repeat)."""
        self.worker_id = f"{socket.gethostname()}:{os.getpid()}:{index}:{self.owner[:12]}"
        self.mirror: optuna.Study | None = None
        self.cursor = TrialCursor(self.study)
        self.pending: list[FrozenTrial] = []
        """Finished trials not yet written."""
        self.written = 0
        self.write_seconds = 0.0
        self._feasible: dict[int, bool] = {}
        self._front: list[FrozenTrial] = []
        """Pareto mode: the feasible front of the trials in :attr:`_planned`."""
        self._planned: set[int] = set()
        """Ids of the trials :meth:`_planning` has seen."""
        """How long the last write took, the wait for the budget lock included [s]."""

    # ------------------------------------------------------------------ shared study
    def _sync(self) -> None:
        """Copy the shared trials finished since the last look into the mirror; count them."""
        assert self.mirror is not None
        sh = self.shared
        for t in self.cursor.new_finished():
            tid = trial_id(t)
            if tid in sh.mirrored:
                continue  # this worker's own, counted when written
            sh.mirrored.add(tid)
            sh.complete += t.state == TrialState.COMPLETE
            sh.failed += t.state == TrialState.FAIL
            label = t.user_attrs.get("warm_start")
            if label is not None:
                sh.warm_labels.add(str(label))
            self.mirror.add_trial(t)

    def _start(self, on_trial: Callable[[FrozenTrial, int], None] | None = None) -> None:
        """Under the lock: sweep, claim a slot, mirror the study, and write the warm-start
        trials the study lacks.

        The warm start is evaluated and written here, under the lock, by whichever worker
        starts first (any number): the workers after it find it stored. Left to one worker
        to write with its first batch, it was lost whenever the others filled the study
        first (``--jobs 4 --trials 200`` kept 4 of the 21).
        """
        requeue: list[dict[str, Any]] = []
        with self.lock:
            if self.index == 0:
                requeue = sweep_stale(self.study)
            slot = int(self.study.user_attrs.get("worker_slots", 0))
            self.study.set_user_attr("worker_slots", slot + 1)
            stored = len(self.study.get_trials(deepcopy=False))
            self.mirror = optuna.create_study(
                directions=self.config.directions,
                sampler=make_sampler(self.config.sampler,
                                     worker_seed(self.config.seed, slot, stored),
                                     self.config.mode))
            self._sync()
            missing = [(params, label) for params, label
                       in warm_start(self.plant.scenario.weights, self.dists)
                       if label not in self.shared.warm_labels]
            if missing and self.shared.complete < self.config.trials:
                batch = [self._evaluate((params, {"warm_start": label}))
                         for params, label in missing]
                for k in range(0, len(batch), BATCH_TRIALS):  # a write is a batch at most
                    self._count(*self._write(batch[k:k + BATCH_TRIALS]), on_trial)
        for params in requeue:
            self.mirror.enqueue_trial(params, user_attrs={"requeued": "swept RUNNING trial"})

    # ------------------------------------------------------------------ one trial
    def _evaluate(self, fixed: tuple[dict[str, float], dict[str, Any]] | None = None
                  ) -> FrozenTrial:
        """Ask the mirror (or take ``fixed`` params and attributes), design, measure, tell."""
        assert self.mirror is not None
        config = self.config
        if fixed is not None:
            self.mirror.enqueue_trial(fixed[0], user_attrs=fixed[1])
        trial = self.mirror.ask(self.dists)
        trial.set_user_attr("worker", self.worker_id)
        params = trial.params  # a deep copy on every read
        w: Weights | GainSpec = Weights(**{name: params[f"w_{name}"]
                                           for name in TABLE3_VARIABLES})
        try:
            if fixed is not None and DESIGN_GAIN in fixed[1]:
                w = gain_record_spec(fixed[1][DESIGN_GAIN], f"trial {trial.number}")
            m = objectives.measure(self.plant, config.method, w, comfort=config.comfort,
                                   controller=config.controller_kind)
            values = m.values(config.mode)
            if not all(math.isfinite(v) for v in values):
                raise HalfcarError("objective is not finite")
        except HalfcarError as exc:
            trial.set_user_attr("fail_reason", " ".join(str(exc).split()))
            return self.mirror.tell(trial, state=TrialState.FAIL)
        for name, c in m.constraints.items():
            trial.set_constraint(name, c)
        # a response the loop does not compute (the Wk rows of an LQG design measured on the
        # raw comfort) is NaN in the measures and left out of the record: the stored-study
        # check accepts finite numbers only
        trial.set_user_attr("x90", {k: v for k, v in m.x90.items() if math.isfinite(v)})
        for key, value in m.condition_attrs().items():  # robust scenarios only
            trial.set_user_attr(key, value)
        trial.set_user_attr("spectral_abscissa", m.spectral_abscissa)
        if m.gain:
            trial.set_user_attr("gain", m.gain)
        if m.robust:
            trial.set_user_attr("robust", {k: v for k, v in m.robust.items()
                                           if math.isfinite(v)})
        if config.mode == "penalty":
            trial.set_user_attr("objectives", {"comfort": m.comfort, "handling": m.handling,
                                               "force": m.force})
        return self.mirror.tell(trial, values)

    def _pending(self, state: TrialState = TrialState.COMPLETE) -> int:
        """How many unwritten trials are in ``state``."""
        return sum(t.state == state for t in self.pending)

    def _flush(self, on_trial: Callable[[FrozenTrial, int], None] | None) -> bool:
        """Write the batch (see the module docstring); False once the study is full."""
        batch, self.pending = self.pending, []
        self._sync()  # most of the reading outside the lock; what comes meanwhile, inside
        t0 = time.monotonic()
        with self.lock:
            self._sync()
            keep, ids = self._write(batch)
        self.write_seconds = time.monotonic() - t0
        self._count(keep, ids, on_trial)
        return self.shared.complete < self.config.trials

    def _write(self, batch: list[FrozenTrial]) -> tuple[list[FrozenTrial], list[int]]:
        """Under the lock, just after :meth:`_sync`: write what of ``batch`` fits the budget
        (a warm-start trial another worker wrote is dropped); return it and its ids."""
        sh = self.shared
        room = self.config.trials - sh.complete
        keep = []
        for frozen in batch:
            label = frozen.user_attrs.get("warm_start")
            if label is not None and label in sh.warm_labels:
                continue  # another worker wrote it first
            if frozen.state == TrialState.COMPLETE:
                if room <= 0:
                    continue
                room -= 1
            if label is not None:
                sh.warm_labels.add(str(label))
            keep.append(frozen)
        return keep, write_finished_trials(self.study, keep, self.cursor)

    def _count(self, keep: list[FrozenTrial], ids: list[int],
               on_trial: Callable[[FrozenTrial, int], None] | None) -> None:
        """Count the trials :meth:`_write` wrote."""
        sh = self.shared
        sh.mirrored.update(ids)
        for frozen in keep:
            if frozen.state == TrialState.COMPLETE:
                sh.complete += 1
            else:
                sh.failed += 1
            self.written += 1
            if on_trial is not None:
                on_trial(frozen, sh.complete)

    # ------------------------------------------------------------------ refinement
    def _is_feasible(self, t: FrozenTrial) -> bool:
        """:func:`is_feasible`, remembered per finished trial (planning reads every trial at
        every claim)."""
        tid = trial_id(t)
        known = self._feasible.get(tid)
        if known is None:
            known = is_feasible(t)
            if t.state.is_finished():
                self._feasible[tid] = known
        return known

    def _claim_record(self, now: float) -> dict[str, Any]:
        """This worker's claim of a refinement task at time ``now`` [s since the epoch]."""
        return {"worker": self.worker_id, "owner": self.owner, "machine": MACHINE,
                "pid": os.getpid(), "time": now}

    def _claim_live(self, claim: Any, now: float) -> bool:
        """Whether a stored claim still holds its task: a finished one always; otherwise a
        lease of :data:`CLAIM_TTL` from its time (a time that is not a number, or more than
        :data:`CLAIM_CLOCK_SKEW` ahead of ``now``, is no claim), ended at once when it was
        made on this machine (:data:`MACHINE`) by a process that is gone."""
        if not isinstance(claim, dict):
            return False
        if "result" in claim:
            return True  # done, without a better design
        t = claim.get("time")
        if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
            return False
        if not -CLAIM_CLOCK_SKEW <= now - t < CLAIM_TTL:
            return False
        pid = claim.get("pid")
        if MACHINE is not None and claim.get("machine") == MACHINE and isinstance(pid, int) \
                and not isinstance(pid, bool) and pid > 0:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return False
            except PermissionError:
                pass
        return True

    def _planning(self, trials: list[FrozenTrial]) -> list[FrozenTrial]:
        """The trials the refinement is planned from: in pareto mode the feasible front
        (the front at the last claim and the trials since; a dominated trial stays
        dominated), which gives the plan of all ``trials`` (:func:`plan_tasks` plans from
        the front alone) at a fraction of the cost on a large study; in penalty mode, all
        (it starts from every feasible design)."""
        if self.config.mode != "pareto":
            return trials
        fresh = [t for t in trials if trial_id(t) not in self._planned]
        self._planned.update(trial_id(t) for t in fresh)
        candidates = self._front + [t for t in fresh if self._is_feasible(t)]
        if candidates:
            keep = pareto_mask(np.array([t.values for t in candidates], dtype=float))
            self._front = [t for t, k in zip(candidates, keep, strict=True) if k]
        return self._front

    def _claim(self) -> RefineTask | None:
        """Under the lock: the first refinement task nobody has done or is doing, claimed."""
        assert self.mirror is not None
        if self.mirror.get_trials(deepcopy=False, states=(TrialState.WAITING,)):
            return None  # warm-start trials first
        with self.lock:
            self._sync()
            trials = self.study.get_trials(deepcopy=False)
            done = {t.user_attrs.get("refine_key") for t in trials}
            attrs = self.study.user_attrs
            now = time.time()
            # no LQG gain task on operating conditions: its solve measures the nominal loop
            gain = self.config.gain_refine and not (
                self.config.controller_kind == "lqg"
                and self.config.scenario.conditions is not None)
            planned = self._planning(trials)
            if gain and self.config.mode == "pareto" and all(
                    is_gain_trial(t) for t in planned):
                planned = trials  # no feasible weights: gain tasks from the nearest ones
            starts = (STATE_GAIN_STARTS if self.config.controller_kind == "state"
                      and not self.quick_gain else 1)
            for task in plan_tasks(planned, self.config.mode, feasible=self._is_feasible,
                                   gain=gain, gain_starts=starts,
                                   scenario_trial=scenario_weights_trial(trials),
                                   screen=self.screen):
                if task.key in done or self._claim_live(attrs.get(f"refine:{task.key}"), now):
                    continue
                self.study.set_user_attr(f"refine:{task.key}", self._claim_record(now))
                return task
        return None

    def _refine(self, task: RefineTask) -> tuple[dict[str, float], dict[str, Any]] | None:
        """Solve ``task``: the improved params and their attributes, or None (recorded)."""
        extra: dict[str, Any] = {}
        params: dict[str, float] | None
        origin: dict[str, Any] = {"refined_from": task.start}
        if task.starts:
            k, spec, evaluations = run_screened_gain_task(
                self.plant, self.config.method, self.config.comfort, task.starts)
            params = None if spec is None else dict(task.starts[k])
            if spec is not None:
                extra[DESIGN_GAIN] = spec.to_record()
                origin = {"gain_start": f"random start {k + 1} of {len(task.starts)}"}
        elif task.kind == GAIN:
            spec, evaluations = run_gain_task(self.plant, self.config.method,
                                              self.config.comfort, task.params,
                                              controller=self.config.controller_kind,
                                              rounds=1 if self.quick_gain else STATE_ROUNDS)
            params = None if spec is None else dict(task.params)
            if spec is not None:
                extra[DESIGN_GAIN] = spec.to_record()
        else:
            params, evaluations = run_task(self.plant, self.config.method,
                                           self.config.comfort, task, self.dists,
                                           controller=self.config.controller_kind)
        if params is None:
            with self.lock:
                self.study.set_user_attr(f"refine:{task.key}", {
                    "worker": self.worker_id, "time": time.time(),
                    "result": "no improvement", "evaluations": evaluations})
            return None
        return params, {"refine_key": task.key, "refine_kind": task.kind, **origin,
                        "evaluations": evaluations, **extra}

    # ------------------------------------------------------------------ the loop
    def run(self, on_trial: Callable[[FrozenTrial, int], None] | None = None
            ) -> WorkerOutcome:
        """Run trials until the study holds ``config.trials`` complete ones (or a stop).

        Raises
        ------
        StudyError
            The storage failed (a full disk, a lost server): the batch being written is lost,
            every trial written before is intact.
        """
        try:
            return self._run(on_trial)
        except (sqlalchemy.exc.SQLAlchemyError, optuna.exceptions.StorageInternalError,
                OSError) as exc:
            raise StudyError(f"cannot write to {self.config.storage}: {first_line(root_cause(exc))}"
                             ) from None
        finally:
            self.lock.close()

    def _run(self, on_trial: Callable[[FrozenTrial, int], None] | None) -> WorkerOutcome:
        config = self.config
        self._start(on_trial)
        deadline = None if config.timeout is None else time.monotonic() + config.timeout
        sh = self.shared
        streak = 0
        refining = (refine_budget(config.trials, config.controller_kind) if config.refine
                    else 0)
        # with several workers, each sees the others' trials a batch late: near the start of
        # the refinement, write every trial, so that each worker's count of the study is
        # exact when it decides to refine (else the refinement started up to a batch per
        # other worker late, and the samples took its share: 36 of 100 refined at --jobs 2)
        near_refining = (config.trials - refining - BATCH_TRIALS * (config.jobs - 1)
                         if refining and config.jobs > 1 else math.inf)
        since = time.monotonic()
        while True:
            reason = None
            if self.stop:
                reason = "stopped"
            elif deadline is not None and time.monotonic() > deadline:
                reason = "timeout"
            elif (streak >= FAIL_STREAK
                  or sh.failed + self._pending(TrialState.FAIL) > FAIL_RATIO * config.trials):
                reason = "failures"
            if reason is not None:
                self._flush(on_trial)
                return WorkerOutcome(self.written, reason)
            if (self.pending and (sh.complete + self._pending() >= config.trials
                                  or sh.complete + self._pending() >= near_refining
                                  or len(self.pending) >= BATCH_TRIALS
                                  or time.monotonic() - since >= max(
                                      BATCH_SECONDS, BATCH_LOCK_SHARE * self.write_seconds))):
                if not self._flush(on_trial):
                    break
            if not self.pending:
                if sh.complete >= config.trials:
                    break
                since = time.monotonic()
            task = None
            if refining and sh.complete + self._pending() >= config.trials - refining:
                if self.pending and not self._flush(on_trial):
                    break
                task = self._claim()
            frozen = self._evaluate(self._refine(task) if task is not None else None)
            self.pending.append(frozen)
            streak = streak + 1 if frozen.state == TrialState.FAIL else 0
            if task is not None and not self._flush(on_trial):
                break
        return WorkerOutcome(self.written, "done")
