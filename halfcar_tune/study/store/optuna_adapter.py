"""The few private Optuna calls the search depends on, in one place.

The search writes finished trials whole and in batches (:func:`write_finished_trials`: one
transaction, or one journal append, per batch), reads other workers' trials incrementally
(:class:`TrialCursor`), and fails stale RUNNING trials left by other tools. Optuna has no
public API for any of these, so this module uses ``Study._storage``, ``Study._study_id``,
``FrozenTrial._trial_id``, the RDB storage's session and table models
(``optuna.storages._rdb.models``, schema :data:`TESTED_SCHEMA`) and the journal storage's
backend and replay. Nothing else in halfcar-tune touches Optuna's internals.

How a batch is written:

* RDB (SQLite, PostgreSQL): in one session, the study row is locked (``SELECT ... FOR
  UPDATE``, as Optuna's own ``create_new_trial`` does), the trials are inserted in their final
  state with one multi-row insert per table (trials, params, values, user and system
  attributes, intermediate values), and each trial's ``number`` is the count of the study's
  trials with a smaller id, Optuna's own rule. A crash before the commit writes none of them.
* Journal file: one ``CREATE_TRIAL`` record per trial, exactly as Optuna's
  ``create_new_trial`` with a template trial writes it, appended in one write (one lock, one
  ``fsync``), so the batch's ids are consecutive.
* Any other storage (a Redis journal, whose records of one append may interleave with
  another writer's; Optuna's gRPC proxy), or an RDB schema other than
  :data:`TESTED_SCHEMA`: Optuna's public per-trial path (``create_new_trial`` with a
  template), slower but always right.

They are tested against the Optuna versions below (``tests/study/test_optuna_adapter.py``
writes the same trials both ways and compares what ``optuna.load_study`` reads back): an
upgrade that changes them fails a test instead of corrupting a study.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC
from typing import Any

import optuna
from optuna.distributions import distribution_to_json
from optuna.storages import JournalStorage, RDBStorage
from optuna.trial import FrozenTrial, TrialState

__all__ = ["TESTED_OPTUNA", "TESTED_SCHEMA", "FastReadRDBStorage", "TrialCursor",
           "batched_writes", "fail_running_trial", "trial_id", "write_finished_trial",
           "write_finished_trials"]

TESTED_OPTUNA = ("5.0", "5.1")
"""Optuna release series these private calls are tested against."""
TESTED_SCHEMA = 12
"""``optuna.storages._rdb.models.SCHEMA_VERSION`` (alembic head ``v3.2.0.a``) whose tables
the batched RDB writer fills; with any other schema the public per-trial path is used."""


def trial_id(t: FrozenTrial) -> int:
    """The storage's id of a trial (unique in the storage, unlike ``number``)."""
    return int(t._trial_id)


def _rdb(study: optuna.Study) -> RDBStorage | None:
    """The study's RDB storage, if it has one (Optuna wraps it in a cache)."""
    storage = study._storage
    backend = getattr(storage, "_backend", storage)
    return backend if isinstance(backend, RDBStorage) else None


def batched_writes(study: optuna.Study) -> bool:
    """Whether :func:`write_finished_trials` writes this study's batches in one transaction
    (or one journal append) rather than trial by trial."""
    if isinstance(study._storage, JournalStorage):
        # a file journal appends a batch in one write under its lock, so its records are
        # consecutive; a Redis journal appends record by record (another writer's may come
        # between them), so it takes the per-trial path
        from optuna.storages.journal import JournalFileBackend

        return isinstance(study._storage._backend, JournalFileBackend)
    from optuna.storages._rdb import models

    return _rdb(study) is not None and models.SCHEMA_VERSION == TESTED_SCHEMA


def write_finished_trial(study: optuna.Study, frozen: FrozenTrial) -> int:
    """Write one finished trial (params, values, attributes, constraints) in one transaction;
    return its storage id."""
    return write_finished_trials(study, [frozen])[0]


def write_finished_trials(study: optuna.Study, frozens: Sequence[FrozenTrial],
                          cursor: TrialCursor | None = None) -> list[int]:
    """Write finished trials, all or none (see the module docstring); return their storage
    ids, in order.

    Parameters
    ----------
    cursor : TrialCursor, optional
        The writer's cursor on this study: when no trial it has not seen precedes the batch,
        it moves past the batch, so that its next read does not fetch the batch back.

    Raises
    ------
    ValueError
        A trial is not finished (RUNNING or WAITING); nothing is written.
    """
    for frozen in frozens:
        if not frozen.state.is_finished():
            raise ValueError(f"only finished trials are written, not {frozen.state.name}")
    if not frozens:
        return []
    if not batched_writes(study):
        return [int(study._storage.create_new_trial(study._study_id, template_trial=f))
                for f in frozens]
    if isinstance(study._storage, JournalStorage):  # a file journal (batched_writes)
        ids, before = _journal_write(study._storage, study._study_id, frozens)
    else:
        rdb = _rdb(study)
        assert rdb is not None
        ids, before = _rdb_write(rdb, study._study_id, frozens)
    if cursor is not None:
        cursor.wrote(ids, before)
    return ids


def _rdb_write(rdb: RDBStorage, study_id: int, frozens: Sequence[FrozenTrial]
               ) -> tuple[list[int], int]:
    """Write a batch in one transaction; its ids and the count of the study's trials before
    it."""
    import sqlalchemy
    from optuna.storages._rdb import models
    from optuna.storages._rdb.storage import _create_scoped_session

    with _create_scoped_session(rdb.scoped_session) as session:
        models.StudyModel.find_or_raise_by_id(study_id, session, for_update=True)
        rows = [models.TrialModel(study_id=study_id, number=None, state=f.state,
                                  datetime_start=f.datetime_start,
                                  datetime_complete=f.datetime_complete) for f in frozens]
        session.add_all(rows)
        session.flush()
        ids = [int(r.trial_id) for r in rows]
        trials = models.TrialModel.__table__
        before = session.execute(
            sqlalchemy.select(sqlalchemy.func.count(trials.c.trial_id)).where(
                trials.c.study_id == study_id, trials.c.trial_id < min(ids))).scalar_one()
        # Optuna's numbering rule (the count of the study's trials with a smaller id), for
        # the whole batch in one statement
        past = trials.alias("past")
        session.execute(trials.update().where(trials.c.trial_id.in_(ids)).values(
            number=sqlalchemy.select(sqlalchemy.func.count(past.c.trial_id)).where(
                past.c.study_id == study_id, past.c.trial_id < trials.c.trial_id
            ).scalar_subquery()))
        params, values, user, system, steps = [], [], [], [], []
        for tid, f in zip(ids, frozens, strict=True):
            for name, value in f.params.items():
                dist = f.distributions[name]
                params.append({"trial_id": tid, "param_name": name,
                               "param_value": dist.to_internal_repr(value),
                               "distribution_json": distribution_to_json(dist)})
            for objective, value in enumerate(f.values or ()):
                stored, kind = models.TrialValueModel.value_to_stored_repr(value)
                values.append({"trial_id": tid, "objective": objective, "value": stored,
                               "value_type": kind})
            user += [{"trial_id": tid, "key": k, "value_json": json.dumps(v)}
                     for k, v in f.user_attrs.items()]
            system += [{"trial_id": tid, "key": k, "value_json": json.dumps(v)}
                       for k, v in f.system_attrs.items()]
            for step, value in f.intermediate_values.items():
                inter, inter_kind = (models.TrialIntermediateValueModel
                                     .intermediate_value_to_stored_repr(value))
                steps.append({"trial_id": tid, "step": step, "intermediate_value": inter,
                              "intermediate_value_type": inter_kind})
        for model, batch in ((models.TrialParamModel, params), (models.TrialValueModel, values),
                             (models.TrialUserAttributeModel, user),
                             (models.TrialSystemAttributeModel, system),
                             (models.TrialIntermediateValueModel, steps)):
            if batch:  # executemany: SQLAlchemy batches the rows into few statements
                session.execute(sqlalchemy.insert(model.__table__), batch)
    return ids, int(before)


def _journal_log(study_id: int, f: FrozenTrial) -> dict[str, Any]:
    """The ``CREATE_TRIAL`` record Optuna's ``JournalStorage.create_new_trial`` writes for a
    template trial (Optuna 5.1, ``optuna/storages/journal/_storage.py``)."""
    multi = f.values is not None and len(f.values) > 1
    log: dict[str, Any] = {
        "study_id": study_id,
        "datetime_start": (f.datetime_start.astimezone(UTC).isoformat(
            timespec="microseconds") if f.datetime_start else None),
        "state": f.state,
        "value": None if multi else f.value,
        "values": f.values if multi else None,
    }
    if f.datetime_complete:
        log["datetime_complete"] = f.datetime_complete.astimezone(UTC).isoformat(
            timespec="microseconds")
    log["distributions"] = {k: distribution_to_json(d) for k, d in f.distributions.items()}
    log["params"] = {k: f.distributions[k].to_internal_repr(v) for k, v in f.params.items()}
    log["user_attrs"] = f.user_attrs
    log["system_attrs"] = f.system_attrs
    log["intermediate_values"] = f.intermediate_values
    return log


def _journal_write(storage: JournalStorage, study_id: int, frozens: Sequence[FrozenTrial]
                   ) -> tuple[list[int], int]:
    """Append a batch in one write; its ids and the count of the study's trials before it."""
    from optuna.storages.journal._storage import JournalOperation

    with storage._thread_lock:
        worker = storage._replay_result.worker_id
        storage._backend.append_logs([
            {"op_code": JournalOperation.CREATE_TRIAL, "worker_id": worker,
             **_journal_log(study_id, f)} for f in frozens])
        storage._sync_with_backend()
        replay = storage._replay_result
        last = int(replay._last_created_trial_id_by_this_process)
        # one append: the records are replayed one after another, their ids consecutive
        ids = list(range(last - len(frozens) + 1, last + 1))
        before = sum(tid < ids[0] for tid in replay._study_id_to_trial_ids[study_id])
    return ids, before


def _local(value: Any) -> Any:
    """A naive-UTC datetime of Optuna's RDB tables as the naive local time Optuna returns."""
    return None if value is None else value.replace(tzinfo=UTC).astimezone().replace(tzinfo=None)


def _rdb_read(rdb: RDBStorage, study_id: int, after: int, also: set[int]) -> list[FrozenTrial]:
    """The study's trials with an id above ``after`` or in ``also``, read with one plain
    query per table (no ORM objects): what ``RDBStorage._get_trials`` returns, several
    times faster."""
    import sqlalchemy
    from optuna.distributions import json_to_distribution
    from optuna.storages._rdb import models
    from optuna.storages._rdb.storage import _create_scoped_session

    trials = models.TrialModel.__table__
    which = trials.c.trial_id > after
    if also:
        which = sqlalchemy.or_(which, trials.c.trial_id.in_(sorted(also)))
    which = sqlalchemy.and_(trials.c.study_id == study_id, which)

    def children(table: Any, *columns: str, order: str) -> Any:
        """The rows of a child table that belong to ``heads``: each query sees its own
        snapshot, so rows of a trial committed after the heads were read are left out (the
        next read returns that trial whole)."""
        cols = [table.c.trial_id, *(table.c[c] for c in columns)]
        rows = session.execute(sqlalchemy.select(*cols).join(
            trials, trials.c.trial_id == table.c.trial_id).where(which).order_by(
            table.c[order])).all()
        return [r for r in rows if r[0] in fields]

    with _create_scoped_session(rdb.scoped_session) as session:
        heads = session.execute(sqlalchemy.select(
            trials.c.trial_id, trials.c.number, trials.c.state, trials.c.datetime_start,
            trials.c.datetime_complete).where(which).order_by(trials.c.trial_id)).all()
        if not heads:
            models.StudyModel.find_or_raise_by_id(study_id, session)  # KeyError, as Optuna
            return []
        fields: dict[int, dict[str, Any]] = {
            h.trial_id: {"params": {}, "distributions": {}, "values": {}, "user_attrs": {},
                         "system_attrs": {}, "intermediate_values": {}} for h in heads}
        dists: dict[str, Any] = {}
        for tid, name, value, dist_json in children(
                models.TrialParamModel.__table__, "param_name", "param_value",
                "distribution_json", order="param_id"):
            dist = dists.get(dist_json)
            if dist is None:
                dist = dists[dist_json] = json_to_distribution(dist_json)
            fields[tid]["params"][name] = dist.to_external_repr(value)
            fields[tid]["distributions"][name] = dist
        for tid, objective, value, kind in children(
                models.TrialValueModel.__table__, "objective", "value", "value_type",
                order="trial_value_id"):
            fields[tid]["values"][objective] = models.TrialValueModel.stored_repr_to_value(
                value, kind)
        for table, key in ((models.TrialUserAttributeModel.__table__, "user_attrs"),
                           (models.TrialSystemAttributeModel.__table__, "system_attrs")):
            for tid, k, value_json in children(table, "key", "value_json",
                                               order=table.primary_key.columns[0].name):
                fields[tid][key][k] = json.loads(value_json)
        inter = models.TrialIntermediateValueModel
        for tid, step, value, kind in children(
                inter.__table__, "step", "intermediate_value", "intermediate_value_type",
                order="trial_intermediate_value_id"):
            fields[tid]["intermediate_values"][step] = (
                inter.stored_repr_to_intermediate_value(value, kind))
    out = []
    for h in heads:
        f = fields[h.trial_id]
        values = f.pop("values")
        out.append(FrozenTrial(
            number=h.number, state=h.state, value=None,
            values=[values[k] for k in sorted(values)] if values else None,
            datetime_start=_local(h.datetime_start),
            datetime_complete=_local(h.datetime_complete), trial_id=h.trial_id, **f))
    return out


class FastReadRDBStorage(RDBStorage):
    """Optuna's RDB storage, reading trials with :func:`_rdb_read` (plain queries, several
    times faster than Optuna's ORM objects: about 0.14 against 1.2 ms a trial of the search
    on SQLite). Every read of ``study.trials`` goes through here, through Optuna's own trial
    cache; with a schema other than :data:`TESTED_SCHEMA`, Optuna's reader is used."""

    def _get_trials(self, study_id: int, states: Any, included_trial_ids: set[int],
                    trial_id_greater_than: int) -> list[FrozenTrial]:
        from optuna.storages._rdb import models

        if models.SCHEMA_VERSION != TESTED_SCHEMA:
            return super()._get_trials(study_id, states, included_trial_ids,
                                       trial_id_greater_than)
        also = {t for t in included_trial_ids if t <= trial_id_greater_than}
        out = _rdb_read(self, study_id, trial_id_greater_than, also)
        return out if states is None else [t for t in out if t.state in states]


@dataclass
class TrialCursor:
    """Reads a study's trials incrementally: each :meth:`new_finished` call returns the
    trials finished since the last call (other workers' and one's own), reading from the
    storage only the trials newer than the newest seen and those seen unfinished."""

    study: optuna.Study
    last_id: int = -1
    """The newest trial id seen."""
    unfinished: set[int] = field(default_factory=set)
    """Ids of trials seen RUNNING or WAITING (written by other tools), read again."""
    seen: int = 0
    """How many distinct trials the cursor has seen (finished or not)."""

    def wrote(self, ids: Sequence[int], before: int) -> None:
        """The cursor's owner wrote trials ``ids``, preceded in the study by ``before``
        trials: if the cursor has seen all of those, it moves past the batch."""
        if before == self.seen and min(ids) > self.last_id:
            self.last_id = max(ids)
            self.seen += len(ids)

    def new_finished(self) -> list[FrozenTrial]:
        """The finished trials this cursor has not returned yet, in id order."""
        rdb = _rdb(self.study)
        if rdb is not None and batched_writes(self.study):
            fresh = _rdb_read(rdb, self.study._study_id, self.last_id, self.unfinished)
        elif rdb is not None:
            fresh = rdb._get_trials(self.study._study_id, None, set(self.unfinished),
                                    self.last_id)
        else:
            fresh = [t for t in self.study._storage.get_all_trials(
                self.study._study_id, deepcopy=False)
                if t._trial_id > self.last_id or t._trial_id in self.unfinished]
        out = []
        for t in sorted(fresh, key=trial_id):
            tid = trial_id(t)
            if tid > self.last_id:
                self.last_id = tid
                self.seen += 1
            if not t.state.is_finished():
                self.unfinished.add(tid)
                continue
            self.unfinished.discard(tid)
            out.append(t)
        return out


def fail_running_trial(study: optuna.Study, t: FrozenTrial, reason: str) -> bool:
    """Mark a RUNNING trial FAIL with a ``fail_reason``; False if it finished meanwhile."""
    storage = study._storage
    try:
        storage.set_trial_user_attr(t._trial_id, "fail_reason", reason)
        return bool(storage.set_trial_state_values(t._trial_id, TrialState.FAIL))
    except optuna.exceptions.UpdateFinishedTrialError:
        return False
