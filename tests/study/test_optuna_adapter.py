"""The private Optuna calls of ``study/store/optuna_adapter.py``: an Optuna upgrade that changes
them fails here instead of corrupting a study."""

from __future__ import annotations

import math
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import optuna
import pytest
from optuna.distributions import (
    CategoricalDistribution,
    FloatDistribution,
    IntDistribution,
)
from optuna.trial import FrozenTrial, TrialState

from halfcar_tune.study.store.optuna_adapter import (
    TESTED_OPTUNA,
    TESTED_SCHEMA,
    TrialCursor,
    batched_writes,
    fail_running_trial,
    trial_id,
    write_finished_trial,
    write_finished_trials,
)
from tests.helpers import postgres_url


def test_optuna_version_is_one_we_tested() -> None:
    assert ".".join(optuna.__version__.split(".")[:2]) in TESTED_OPTUNA, optuna.__version__


@pytest.mark.parametrize("kind", ["sqlite", "journal"])
def test_a_finished_trial_is_written_whole(tmp_path: Path, kind: str) -> None:
    url = (f"sqlite:///{tmp_path / 'a.db'}" if kind == "sqlite"
           else optuna.storages.JournalStorage(
               optuna.storages.journal.JournalFileBackend(str(tmp_path / "a.journal"))))
    study = optuna.create_study(storage=url, study_name="a", directions=["minimize"] * 2)
    mirror = optuna.create_study(directions=["minimize"] * 2)
    t = mirror.ask({"w_x": FloatDistribution(1e-3, 1e3, log=True)})
    t.set_user_attr("x90", {"x": 0.25})
    t.set_constraint("x", -0.5)
    frozen = mirror.tell(t, [1.5, 2.5])
    tid = write_finished_trial(study, frozen)
    (stored,) = study.get_trials()
    assert trial_id(stored) == tid
    assert stored.state == TrialState.COMPLETE
    assert stored.values == [1.5, 2.5] and stored.params == frozen.params
    assert stored.user_attrs["x90"] == {"x": 0.25}
    assert stored.constraints == {"x": -0.5}
    assert stored.distributions == frozen.distributions
    with pytest.raises(ValueError, match="RUNNING"):
        write_finished_trial(study, optuna.trial.create_trial(state=TrialState.RUNNING))


def test_fail_running_trial(tmp_path: Path) -> None:
    study = optuna.create_study(storage=f"sqlite:///{tmp_path / 'b.db'}", study_name="b")
    running = study.ask()
    t = study.get_trials()[0]
    assert t.state == TrialState.RUNNING
    assert fail_running_trial(study, t, "stale")
    t = study.get_trials()[0]
    assert t.state == TrialState.FAIL and t.user_attrs["fail_reason"] == "stale"
    assert not fail_running_trial(study, t, "again")  # finished: left alone
    assert running.number == t.number


def test_rdb_schema_is_the_one_the_batched_writer_fills(tmp_path: Path) -> None:
    """The batched writer inserts into Optuna's tables directly: a new schema must fail here
    (and the writer falls back to Optuna's per-trial path, see ``batched_writes``)."""
    from optuna.storages._rdb import models

    assert models.SCHEMA_VERSION == TESTED_SCHEMA
    storage = optuna.storages.RDBStorage(f"sqlite:///{tmp_path / 'v.db'}")
    assert storage.get_current_version() == storage.get_head_version() == "v3.2.0.a"
    study = optuna.create_study(storage=storage, study_name="v")
    assert batched_writes(study)
    assert not batched_writes(optuna.create_study())  # in memory: Optuna's own path
    columns = {t.name: {c.name for c in t.columns} for t in models.BaseModel.metadata.sorted_tables}
    assert columns["trials"] == {"trial_id", "number", "study_id", "state", "datetime_start",
                                 "datetime_complete"}
    assert columns["trial_params"] == {"param_id", "trial_id", "param_name", "param_value",
                                       "distribution_json"}
    assert columns["trial_values"] == {"trial_value_id", "trial_id", "objective", "value",
                                       "value_type"}
    for table in ("trial_user_attributes", "trial_system_attributes"):
        assert {"trial_id", "key", "value_json"} < columns[table]
    assert {"trial_id", "step", "intermediate_value", "intermediate_value_type"} < columns[
        "trial_intermediate_values"]


def _varied_trials(directions: int) -> list[FrozenTrial]:
    """Finished trials with every kind of field: float/int/categorical params, infinite
    values, a FAIL without values, a PRUNED one with intermediate values, nested attributes,
    constraints, local datetimes."""
    dists: dict[str, Any] = {"w_x": FloatDistribution(1e-3, 1e3, log=True),
                             "n": IntDistribution(1, 9), "kind": CategoricalDistribution(
                                 ["a", "b", None])}
    t0 = datetime(2026, 3, 29, 0, 30, 0, 123456)  # a DST change in Europe
    out = []
    for i in range(7):
        state = (TrialState.FAIL if i == 3 else TrialState.PRUNED if i == 5
                 else TrialState.COMPLETE)
        values = None
        if state == TrialState.COMPLETE:
            values = [float(i) + 0.1 * k for k in range(directions)]
            if i == 4:
                values[0] = math.inf
            if i == 6:
                values[-1] = -math.inf
        attrs: dict[str, Any] = {"x90": {"x": 0.25 * i, "f1": [1, 2]}, "label": f"t{i}",
                                 "none": None}
        system: dict[str, Any] = {"constraints": [-0.5, float(i - 3)]}
        out.append(optuna.trial.create_trial(
            state=state, values=values, params={"w_x": 10.0 ** (i - 3), "n": i + 1,
                                                "kind": ["a", "b", None][i % 3]},
            distributions=dists, user_attrs=attrs, system_attrs=system,
            intermediate_values={0: 1.5, 3: math.inf} if i == 5 else None))
        out[-1].datetime_start = t0 + timedelta(minutes=7 * i)
        out[-1].datetime_complete = t0 + timedelta(minutes=7 * i + 1)
    return out


def _storages(tmp_path: Path) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = [
        ("sqlite", lambda tag: f"sqlite:///{tmp_path / (tag + '.db')}"),
        ("journal", lambda tag: optuna.storages.JournalStorage(
            optuna.storages.journal.JournalFileBackend(str(tmp_path / (tag + ".journal"))))),
    ]
    url = postgres_url()
    if url is not None:
        out.append(("postgresql", lambda tag: url))
    return out


@pytest.mark.parametrize("directions", [1, 3])
def test_a_batch_reads_back_as_optunas_own_writes(tmp_path: Path, directions: int) -> None:
    """The same trials written by the batched writer and by Optuna's public per-trial path
    (``create_new_trial`` with a template) read back identically through
    ``optuna.load_study``, on SQLite, the journal and (if it answers) PostgreSQL; and a
    second batch on a study with trials numbers on."""
    trials = _varied_trials(directions)
    for kind, make in _storages(tmp_path):
        name = f"b{directions}-{tmp_path.name}"
        read = {}
        for tag in ("batched", "optuna"):
            storage = make(f"{tag}{directions}")
            study_name = f"{name}-{tag}"
            study = optuna.create_study(storage=storage, study_name=study_name,
                                        directions=["minimize"] * directions)
            if tag == "batched":
                ids = write_finished_trials(study, trials[:3])
                ids += write_finished_trials(study, trials[3:])
            else:
                ids = [int(study._storage.create_new_trial(study._study_id, template_trial=t))
                       for t in trials]
            loaded = optuna.load_study(study_name=study_name, storage=storage).trials
            assert [trial_id(t) for t in loaded] == ids, kind
            read[tag] = loaded
            if kind == "postgresql":
                optuna.delete_study(study_name=study_name, storage=storage)
        for a, b, t in zip(read["batched"], read["optuna"], trials, strict=True):
            assert a.number == b.number
            assert a.state == b.state == t.state, kind
            assert a.values == b.values == t.values, kind
            assert a.params == b.params == t.params and a.distributions == b.distributions
            assert a.user_attrs == b.user_attrs == t.user_attrs
            assert a.system_attrs == b.system_attrs == t.system_attrs
            assert a.intermediate_values == b.intermediate_values == t.intermediate_values
            assert a.datetime_start == b.datetime_start == t.datetime_start, kind
            assert a.datetime_complete == b.datetime_complete == t.datetime_complete, kind
        assert [t.number for t in read["batched"]] == list(range(len(trials)))


def test_a_batch_is_all_or_nothing(tmp_path: Path) -> None:
    """An unfinished trial in a batch, or a write that fails midway (a value Optuna's column
    cannot hold), writes none of the batch."""
    url = f"sqlite:///{tmp_path / 'c.db'}"
    study = optuna.create_study(storage=url, study_name="c")
    good = _varied_trials(1)[:2]
    with pytest.raises(ValueError, match="RUNNING"):
        write_finished_trials(study, [*good, optuna.trial.create_trial(state=TrialState.RUNNING)])
    bad = optuna.trial.create_trial(value=1.0)
    bad.system_attrs["x"] = object()  # not JSON: fails after the trials rows are inserted
    with pytest.raises(TypeError):
        write_finished_trials(study, [*good, bad])
    assert optuna.load_study(study_name="c", storage=url).trials == []
    assert len(write_finished_trials(study, good)) == 2


@pytest.mark.parametrize("kind", ["sqlite", "journal"])
def test_the_cursor_reads_only_what_is_new(tmp_path: Path, kind: str) -> None:
    """A cursor returns each finished trial once: other writers' (a batch, then a RUNNING
    trial of another tool once it finishes), never its owner's batch back."""
    storage: Any = (f"sqlite:///{tmp_path / 'd.db'}" if kind == "sqlite"
                    else optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(
                        str(tmp_path / "d.journal"))))
    ours = optuna.create_study(storage=storage, study_name="d")
    theirs = optuna.load_study(storage=storage, study_name="d")
    cursor = TrialCursor(ours)
    assert cursor.new_finished() == []
    trials = _varied_trials(1)
    write_finished_trials(ours, trials[:2], cursor)
    assert cursor.new_finished() == []  # our own batch is not fetched back
    write_finished_trials(theirs, trials[2:4])
    running = theirs.ask()
    assert [t.number for t in cursor.new_finished()] == [2, 3]  # 4 seen, RUNNING
    write_finished_trials(ours, trials[4:5], cursor)
    assert cursor.new_finished() == []
    unseen = theirs.ask()
    write_finished_trials(ours, trials[5:6], cursor)  # an unseen trial precedes: read back
    assert [t.number for t in cursor.new_finished()] == [7]
    theirs.tell(running, 0.5)
    theirs.tell(unseen, state=TrialState.FAIL)
    got = cursor.new_finished()
    assert [(t.number, t.state) for t in got] == [(4, TrialState.COMPLETE),
                                                  (6, TrialState.FAIL)]
    assert cursor.new_finished() == []


def test_the_cursor_reads_what_optuna_reads(tmp_path: Path) -> None:
    """The cursor's plain-query reader returns, field for field, the FrozenTrials Optuna's
    RDB storage builds (on SQLite and, if it answers, PostgreSQL)."""
    trials = _varied_trials(3)
    for kind, make in _storages(tmp_path):
        if kind == "journal":
            continue
        storage, name = make("read"), f"read-{tmp_path.name}"
        study = optuna.create_study(storage=storage, study_name=name, directions=["minimize"] * 3)
        for t in trials:  # Optuna's own writes, one by one
            study._storage.create_new_trial(study._study_id, template_trial=t)
        running = study.ask()
        got = TrialCursor(study).new_finished()
        want = [t for t in optuna.load_study(study_name=name, storage=storage).trials
                if t.state.is_finished()]
        assert len(got) == len(want) == len(trials)
        for a, b in zip(got, want, strict=True):
            for attr in ("number", "state", "values", "params", "distributions", "user_attrs",
                         "system_attrs", "intermediate_values", "datetime_start",
                         "datetime_complete", "_trial_id"):
                assert getattr(a, attr) == getattr(b, attr), (kind, attr)
        study.tell(running, [1.0, 2.0, 3.0])
        if kind == "postgresql":
            optuna.delete_study(study_name=name, storage=storage)


def test_only_file_journals_take_the_batched_append() -> None:
    """A journal backend other than a file (Redis appends record by record, so another
    writer's records may come between a batch's) takes Optuna's per-trial path."""
    from optuna.storages.journal import BaseJournalBackend

    class Memory(BaseJournalBackend):
        def __init__(self) -> None:
            self.logs: list[dict[str, Any]] = []

        def read_logs(self, log_number_from: int) -> list[dict[str, Any]]:
            return self.logs[log_number_from:]

        def append_logs(self, logs: list[dict[str, Any]]) -> None:
            self.logs += logs

    study = optuna.create_study(storage=optuna.storages.JournalStorage(Memory()))
    assert not batched_writes(study)
    trials = [t for t in _varied_trials(1)]
    ids = write_finished_trials(study, trials)
    assert [trial_id(t) for t in study.trials] == ids
    assert [t.params for t in study.trials] == [t.params for t in trials]


def test_the_fast_reader_serves_optunas_own_calls(tmp_path: Path) -> None:
    """The storage halfcar-tune opens reads trials with the plain-query reader behind
    Optuna's own calls (``study.trials``, state filters, a missing study's KeyError) and
    returns what Optuna's ORM reader returns."""
    from halfcar_tune.study.store.optuna_adapter import FastReadRDBStorage
    from halfcar_tune.study.store.storage import parse_storage

    url = f"sqlite:///{tmp_path / 'f.db'}"
    fast = parse_storage(url).open()
    assert isinstance(fast, FastReadRDBStorage)
    study = optuna.create_study(storage=fast, study_name="f", directions=["minimize"] * 3)
    write_finished_trials(study, _varied_trials(3))
    running = study.ask()
    plain = optuna.storages.RDBStorage(url)
    sid = study._study_id
    for states in (None, (TrialState.COMPLETE,), (TrialState.RUNNING, TrialState.FAIL)):
        a = fast.get_all_trials(sid, states=states)
        b = plain.get_all_trials(sid, states=states)
        assert a == b and len(a) > 0
    assert optuna.load_study(study_name="f", storage=fast).trials == optuna.load_study(
        study_name="f", storage=plain).trials
    with pytest.raises(KeyError):
        fast.get_all_trials(sid + 99)
    study.tell(running, [1.0, 2.0, 3.0])
