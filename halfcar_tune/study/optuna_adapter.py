"""The few private Optuna calls the search depends on, in one place.

The search writes finished trials whole (``create_new_trial`` with a template trial, one
transaction) and fails stale RUNNING trials left by other tools. Optuna has no public API for
either, so these functions use ``Study._storage``, ``Study._study_id`` and
``FrozenTrial._trial_id``. They are tested against the Optuna versions below
(``tests/study/test_optuna_adapter.py``): an upgrade that changes them fails a test instead
of corrupting a study.
"""

from __future__ import annotations

import optuna
from optuna.trial import FrozenTrial, TrialState

__all__ = ["TESTED_OPTUNA", "fail_running_trial", "trial_id", "write_finished_trial"]

TESTED_OPTUNA = ("5.0", "5.1")
"""Optuna release series these private calls are tested against."""


def trial_id(t: FrozenTrial) -> int:
    """The storage's id of a trial (unique in the storage, unlike ``number``)."""
    return int(t._trial_id)


def write_finished_trial(study: optuna.Study, frozen: FrozenTrial) -> int:
    """Write a finished trial (params, values, attributes, constraints) in one transaction;
    return its storage id."""
    if not frozen.state.is_finished():
        raise ValueError(f"only finished trials are written, not {frozen.state.name}")
    return int(study._storage.create_new_trial(study._study_id, template_trial=frozen))


def fail_running_trial(study: optuna.Study, t: FrozenTrial, reason: str) -> bool:
    """Mark a RUNNING trial FAIL with a ``fail_reason``; False if it finished meanwhile."""
    storage = study._storage
    try:
        storage.set_trial_user_attr(t._trial_id, "fail_reason", reason)
        return bool(storage.set_trial_state_values(t._trial_id, TrialState.FAIL))
    except optuna.exceptions.UpdateFinishedTrialError:
        return False
