"""Opening a study: created atomically, checked against the model it was made with.

Creation happens under the study's :class:`~halfcar_tune.study.store.storage.BudgetLock`: the
storage's tables, the study and every attribute are written by one creator while the others
wait, and the attribute ``created_by`` is written last. So copies of one command started
together on several machines all open the same complete study, and a creator killed half-way
leaves a study (without ``created_by`` and without trials) that the next command completes.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import optuna
import sqlalchemy.exc

from halfcar_tune import __version__
from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.errors import HalfcarError, StudyError
from halfcar_tune.model.scenario import Scenario, list_scenarios, load_scenario
from halfcar_tune.study.problem.config import SearchConfig
from halfcar_tune.study.store.fingerprint import (
    HARDWARE_KEYS,
    digest,
    first_difference,
    model_identity,
    records_hardware,
    scenario_from_identity,
)
from halfcar_tune.study.store.storage import (
    BudgetLock,
    StorageSpec,
    first_line,
    parse_storage,
    root_cause,
)
from halfcar_tune.study.store.stored import check_study

__all__ = ["CREATED_BY", "load_existing_study", "open_or_create_study", "study_hardware_scenario",
           "study_scenario"]

CREATED_BY = f"halfcar-tune {__version__}"
"""The last attribute written at creation: its presence means the study is complete."""

_CHECKED = ("scenario", "method", "mode", "comfort")


def _show(v: Any) -> str:
    if isinstance(v, float) and math.isfinite(v):
        return f"{v:.10g}"
    return repr(v)


def _check(study: optuna.Study, config: SearchConfig, identity: dict[str, Any]) -> None:
    attrs = study.user_attrs
    want = config.study_attrs()
    name = config.study_name
    for k in _CHECKED:
        if attrs.get(k) != want[k]:
            raise StudyError(
                f"study {name!r} was made with {k}={attrs.get(k)!r}, not {want[k]!r}: choose "
                "another --study-name or the study's own options")
    if len(study.directions) != len(config.directions):
        raise StudyError(f"study {name!r} has {len(study.directions)} objectives, "
                         f"mode {config.mode!r} needs {len(config.directions)}")
    stored = attrs.get("model")
    if isinstance(stored, dict):
        if not records_hardware(stored):  # made before studies recorded their hardware:
            # the rest must match; the hardware is adopted and the old verdicts, made on a
            # car nobody recorded, are not read (front.read_verdicts)
            identity = {k: v for k, v in identity.items()
                        if k not in HARDWARE_KEYS or k in stored}
        diff = first_difference(stored, identity)
        if diff is not None:
            key, old, new = diff
            raise StudyError(
                f"study {name!r} was made on another model: {key}={_show(old)} there, "
                f"{_show(new)} in this scenario; choose another --study-name or the study's "
                "own scenario")


def _write_attrs(study: optuna.Study, config: SearchConfig, identity: dict[str, Any]) -> None:
    for k, v in config.study_attrs().items():
        study.set_user_attr(k, v)
    study.set_user_attr("model", identity)
    study.set_user_attr("model_digest", digest(identity))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study.set_metric_names(config.metric_names)
    study.set_user_attr("created_by", CREATED_BY)


def _created_files(spec: StorageSpec) -> list[Path]:
    """The files opening ``spec`` creates, if its file does not exist yet (called under the
    budget lock, so that no other creator can be between the check and the creation). The
    lock file itself is never among them: removing a lock file another process holds would
    let a third one lock a new file beside it."""
    if spec.path is None or spec.path.exists():
        return []
    p = spec.path
    return [p, p.with_name(p.name + "-wal"), p.with_name(p.name + "-shm"),
            p.with_name(p.name + "-journal"), p.with_name(p.name + ".lock")]


def _create_or_complete(storage: Any, config: SearchConfig, identity: dict[str, Any]
                        ) -> optuna.Study:
    study = optuna.create_study(storage=storage, study_name=config.study_name,
                                directions=config.directions, load_if_exists=True)
    if study.user_attrs.get("created_by") or study.get_trials(deepcopy=False):
        check_study(study)  # a tampered attribute: one line, before anything reads it
        _check(study, config, identity)
        if not records_hardware(study.user_attrs.get("model")):  # made by an older version
            study.set_user_attr("model", identity)  # (checked above): adopt it
            study.set_user_attr("model_digest", digest(identity))
    else:  # new, or its creator was killed half-way (it holds no trial yet)
        if len(study.directions) != len(config.directions):
            raise StudyError(
                f"study {config.study_name!r} has {len(study.directions)} objectives, "
                f"mode {config.mode!r} needs {len(config.directions)}")
        _write_attrs(study, config, identity)
    return study


def _remove(files: list[Path]) -> None:
    for p in files:
        p.unlink(missing_ok=True)


def open_or_create_study(config: SearchConfig) -> tuple[optuna.Study, StorageSpec]:
    """Open the study (creating it if new), checking it matches ``config``.

    Raises
    ------
    StudyError
        The storage cannot be opened, or the study was made with other options or on
        another model. A storage file this call created is removed again.
    """
    spec = parse_storage(config.storage)
    plant = prepare(config.scenario)
    identity = model_identity(plant, config.distributions, config.controller_kind)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if spec.kind == "journal" and spec.path is not None and spec.path.exists():
        spec.open(writable=False)  # a garbage file is refused before a lock file is made
    lock = BudgetLock(spec, config.study_name)
    try:
        with lock:
            new_files = _created_files(spec)
            try:
                storage = spec.open()
                study = _create_or_complete(storage, config, identity)
            except (optuna.exceptions.StorageInternalError, sqlalchemy.exc.SQLAlchemyError,
                    OSError) as exc:
                _remove(new_files)
                raise StudyError(f"cannot open study {config.study_name!r}: "
                                 f"{first_line(root_cause(exc))}") from None
            except HalfcarError:
                _remove(new_files)  # still under the lock: nobody has opened them
                raise
    finally:
        lock.close()
    return study, spec


def study_scenario(study: optuna.Study) -> Scenario:
    """The scenario a study was made on, rebuilt from the model the study stores.

    Nothing stored in the study is followed as a path (a shared database is data, not
    instructions). A study made before studies stored their model is read as the bundled
    scenario of its name, if there is one.

    Raises
    ------
    StudyError
        The stored model is invalid, or an old study names no bundled scenario.
    """
    attrs = study.user_attrs
    name = str(attrs.get("scenario", ""))
    model = attrs.get("model")
    if isinstance(model, dict):
        return scenario_from_identity(model, name=name,
                                      description=str(attrs.get("scenario_description", "")),
                                      limits_preset=str(attrs.get("limits_preset", "paper")))
    if name in list_scenarios():
        return load_scenario(name)
    raise StudyError(f"study {study.study_name!r} was made by an older halfcar-tune on "
                     f"scenario {name!r}, which is not bundled: rerun `halfcar-tune run` on it "
                     "with its scenario file to record its model")


def study_hardware_scenario(study: optuna.Study) -> Scenario:
    """:func:`study_scenario` with the study's own hardware (``[actuator]``, ``[stops]``), for
    simulating its designs as ``verify --scenario`` of the study's scenario does.

    Raises
    ------
    StudyError
        The study records no hardware (made before studies did: its verdicts and its
        simulations would be on a guessed car), or :func:`study_scenario` fails.
    """
    if not records_hardware(study.user_attrs.get("model")):
        raise StudyError(f"study {study.study_name!r} records no hardware ([actuator], [stops]; "
                         "made by an older halfcar-tune): resume it with `halfcar-tune run` "
                         "on its scenario file to record it")
    return study_scenario(study)


def study_controller(study: optuna.Study) -> str:
    """The controller a study's designs are (``state`` or ``lqg``), from its stored model.

    Raises
    ------
    StudyError
        The stored value is neither (a damaged or foreign study).
    """
    model = study.user_attrs.get("model")
    value = model.get("controller", "state") if isinstance(model, dict) else "state"
    if value not in ("state", "lqg"):
        raise StudyError(f"study {study.study_name!r}: attribute model.controller is "
                         f"{str(value)[:40]!r}, not state or lqg")
    return str(value)


def load_existing_study(study_name: str, storage: str) -> optuna.Study:
    """Load a study that must exist, its attributes checked
    (:func:`~halfcar_tune.study.store.stored.check_study`); raise :class:`StudyError` otherwise."""
    spec = parse_storage(storage)
    if spec.path is not None and not spec.path.exists():
        raise StudyError(f"no study {study_name!r}: storage file {spec.path} does not exist")
    st = spec.open(writable=False)  # reading needs no write access and changes nothing
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    # the names only: the summaries compute each study's best trials from its (unchecked)
    # attributes
    names = [s.study_name for s in st.get_all_studies()]
    if study_name not in names:
        known = ", ".join(names) if names else "none"
        raise StudyError(f"no study {study_name!r} in {storage} (studies there: {known})")
    study = optuna.load_study(study_name=study_name, storage=st)
    check_study(study)
    return study
