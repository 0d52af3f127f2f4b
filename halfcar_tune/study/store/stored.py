"""What a shared study holds, checked: every attribute halfcar-tune reads from a study (its
own and its trials' user and system attributes, and the trials' parameters) parsed into a
typed value, or refused in one line naming the trial and the attribute.

A study is shared data: anyone who can write the database can write any value. The study is
checked when it is opened (:func:`check_study`, called by
:func:`~halfcar_tune.study.store.opening.open_or_create_study` and
:func:`~halfcar_tune.study.store.opening.load_existing_study`), so that ``run``, ``export``,
``crosscheck`` and the reports fail with a :class:`~halfcar_tune.errors.StudyError` (exit 2)
instead of a traceback, and a damaged model identity refuses the run instead of letting any
scenario into the study.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import optuna
from optuna.distributions import FloatDistribution
from optuna.trial import FrozenTrial

from halfcar_tune.errors import StudyError

__all__ = ["Claim", "check_study", "parse_claim", "whole_number"]


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def whole_number(v: Any) -> int | None:
    """``v`` as a whole number >= 0, or None if it is not one."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    if v < 0 or v != int(v):
        return None
    return int(v)


@dataclass(frozen=True)
class Claim:
    """A refinement claim, the study attribute ``refine:<task key>``."""

    worker: str
    """Who claimed it."""
    time: float
    """When [s since the epoch]."""
    result: str | None
    """``no improvement`` once done without a better design, None while claimed."""
    evaluations: int
    """Design evaluations the refinement spent (0 while claimed)."""


def parse_claim(value: Any) -> Claim | None:
    """The claim a ``refine:<key>`` study attribute holds, or None if it is not one."""
    if not isinstance(value, dict) or not isinstance(value.get("worker", ""), str):
        return None
    t = value.get("time", 0.0)
    result = value.get("result")
    evaluations = whole_number(value.get("evaluations", 0))
    if not _finite(t) or (result is not None and not isinstance(result, str)) \
            or evaluations is None:
        return None
    return Claim(str(value.get("worker", "")), float(t), result, evaluations)


def _mapping_of(check: Callable[[Any], bool]) -> Callable[[Any], bool]:
    return lambda v: isinstance(v, dict) and all(isinstance(k, str) and check(x)
                                                 for k, x in v.items())


def _text(v: Any) -> bool:
    return isinstance(v, str)


_TRIAL_ATTRS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "x90": (_mapping_of(_finite), "a mapping of finite numbers"),
    "gain": (_mapping_of(_finite), "a mapping of finite numbers"),
    "objectives": (_mapping_of(_finite), "a mapping of finite numbers"),
    "x90_conditions": (_mapping_of(_mapping_of(_finite)),
                       "a mapping of conditions to mappings of finite numbers"),
    "worst_condition": (_mapping_of(_text), "a mapping of texts"),
    "evaluations": (lambda v: whole_number(v) is not None, "a whole number >= 0"),
    "refined_from": (lambda v: whole_number(v) is not None, "a whole number >= 0"),
    "refine_key": (_text, "a text"),
    "refine_kind": (_text, "a text"),
    "warm_start": (_text, "a text"),
    "fail_reason": (_text, "a text"),
    "spectral_abscissa": (_finite, "a finite number"),
}
"""The trial user attributes halfcar-tune reads, what each must be and how it is said."""

_STUDY_ATTRS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "model": (lambda v: isinstance(v, dict), "a model identity"),
    "worker_slots": (lambda v: whole_number(v) is not None, "a whole number >= 0"),
    "mode": (lambda v: v in ("pareto", "penalty"), "pareto or penalty"),
    "method": (lambda v: v in ("adm", "cm"), "adm or cm"),
    "comfort": (lambda v: v in ("raw", "wk"), "raw or wk"),
    "scenario": (_text, "a text"),
    "scenario_description": (_text, "a text"),
    "limits_preset": (_text, "a text"),
    "hypervolume": (lambda v: v is None or _finite(v), "a finite number"),
}
"""The study user attributes halfcar-tune reads (``refine:<key>`` apart: :func:`parse_claim`)."""


def _show(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."


def _trial_problem(t: FrozenTrial) -> str | None:
    for key, value in t.user_attrs.items():
        spec = _TRIAL_ATTRS.get(key)
        if spec is not None and not spec[0](value):
            return f"trial {t.number}: user attribute {key} = {_show(value)} is not {spec[1]}"
    for key, value in t.system_attrs.items():
        if key.startswith("constraints:") and not _finite(value):
            return (f"trial {t.number}: system attribute {key} = {_show(value)} is not a finite "
                    "number")
    for name, value in t.params.items():
        d = t.distributions.get(name)
        if not _finite(value):
            return f"trial {t.number}: parameter {name} = {_show(value)} is not a finite number"
        if isinstance(d, FloatDistribution) and not d.low <= value <= d.high:
            return (f"trial {t.number}: parameter {name} = {_show(value)} is outside its "
                    f"distribution [{d.low:g}, {d.high:g}]")
    if t.values is not None and not all(isinstance(v, float) for v in t.values):
        return f"trial {t.number}: values {_show(t.values)} are not numbers"
    return None


def _study_problem(study: optuna.Study) -> str | None:
    for key, value in study.user_attrs.items():
        spec = _STUDY_ATTRS.get(key)
        if spec is not None and not spec[0](value):
            return f"study attribute {key} = {_show(value)} is not {spec[1]}"
        if key.startswith("refine:") and parse_claim(value) is None:
            return f"study attribute {key} = {_show(value)} is not a refinement claim"
    return None


def check_study(study: optuna.Study) -> None:
    """Check every attribute and parameter halfcar-tune reads from ``study``.

    Raises
    ------
    StudyError
        One of them is not what halfcar-tune writes there (a tampered or damaged study); the
        one-line message names the trial (if any), the attribute and its value.
    """
    problem = _study_problem(study)
    if problem is None:
        for t in study.get_trials(deepcopy=False):
            problem = _trial_problem(t)
            if problem is not None:
                break
    if problem is not None:
        raise StudyError(f"study {study.study_name!r} is damaged: {problem}; repair or delete "
                         "it, or choose another --study-name")
