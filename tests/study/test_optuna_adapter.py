"""The private Optuna calls of ``study/optuna_adapter.py``: an Optuna upgrade that changes
them fails here instead of corrupting a study."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from optuna.distributions import FloatDistribution
from optuna.trial import TrialState

from halfcar_tune.study.optuna_adapter import (
    TESTED_OPTUNA,
    fail_running_trial,
    trial_id,
    write_finished_trial,
)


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
