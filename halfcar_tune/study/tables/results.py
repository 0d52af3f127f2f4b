"""A study's trials as tables: every trial, and the feasible Pareto front."""

from __future__ import annotations

import json
import math
from typing import Any

import optuna
import pandas as pd
from optuna.trial import FrozenTrial, TrialState

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.errors import StudyError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.problem.design_spec import DESIGN_GAIN, DesignSpec
from halfcar_tune.study.problem.front import is_feasible, pareto_mask
from halfcar_tune.study.problem.objectives import OBJECTIVES
from halfcar_tune.study.problem.robustness_terms import ROBUST_COLUMNS as ROBUST_COLUMN_DOCS
from halfcar_tune.study.verification.front import read_verdicts

__all__ = [
    "best_feasible_designs",
    "best_feasible_weights",
    "condition_columns",
    "pareto_frame",
    "row_design",
    "row_weights",
    "study_conditions",
    "trial_objectives",
    "trials_frame",
    "unverified_note",
]


def trial_objectives(t: FrozenTrial, mode: str) -> dict[str, float]:
    """``comfort, handling, force`` (and ``score`` in penalty mode) of a finished trial."""
    if t.state != TrialState.COMPLETE or t.values is None:
        return {k: math.nan for k in OBJECTIVES}
    if mode == "pareto":
        return dict(zip(OBJECTIVES, t.values, strict=True))
    out = dict(t.user_attrs.get("objectives", {}))
    out["score"] = t.values[0]
    return out


WEIGHTING_COLUMNS = ("weighting", DESIGN_GAIN)
"""Columns of :func:`trials_frame` on the kind of design: ``bryson`` (the ten weights
``w_<name>``) or ``gain`` (a gain and its matched weighting, the ``w_<name>`` empty;
``design_gain``: ``{"K": rows, "R": rows}`` as JSON text, SI units)."""
REFINE_COLUMNS = ("refined_from", "refine_kind", "evaluations")
"""Columns of :func:`trials_frame` on local refinement."""
GAIN_COLUMNS = ("min_damping", "gain_position", "gain_rate", "step_force_f1", "step_force_f2",
                "noise_force_f1", "noise_force_f2")
"""Columns of :func:`trials_frame` on the design's gain
(:func:`~halfcar_tune.study.problem.objectives.gain_summary`)."""
ROBUST_COLUMNS: tuple[str, ...] = tuple(ROBUST_COLUMN_DOCS)
"""Columns of :func:`trials_frame` on the design's robustness, filled where the scenario sets
``[robustness]`` limits (:data:`~halfcar_tune.study.problem.robustness_terms.ROBUST_COLUMNS`)."""
VERIFY_COLUMNS = ("linear_feasible", "verified", "verify_reasons")
"""Columns of :func:`trials_frame` on the time-domain verification."""


def trials_frame(study: optuna.Study) -> pd.DataFrame:
    """One row per trial: ``number, state, w_<name>, weighting, design_gain, comfort,
    handling, force, [score], feasible, x90_<name>, fail_reason, refined_from, refine_kind,
    evaluations, linear_feasible, verified, verify_reasons`` (``refined_from ...
    evaluations``: the trial a refinement started from and the objective it minimised, empty
    for a sampled trial, and the design evaluations the trial cost; ``linear_feasible``:
    every limit met by the covariance; ``verified``: ``pass``, ``fail`` or empty, the
    time-domain verdict (:mod:`halfcar_tune.study.verification.front`), with its
    ``verify_reasons``; a design that failed it is not ``feasible``). On a study with
    operating conditions the objectives and ``x90_<name>`` are the worst case over the
    conditions, and :func:`condition_columns` follow."""
    mode = study.user_attrs.get("mode", "pareto" if len(study.directions) == 3 else "penalty")
    conditions = study_conditions(study)
    verdicts = read_verdicts(study.user_attrs)
    rows: list[dict[str, Any]] = []
    for t in study.get_trials(deepcopy=False):
        row: dict[str, Any] = {"number": t.number, "state": t.state.name}
        gain_record = t.user_attrs.get(DESIGN_GAIN)
        for name in TABLE3_VARIABLES:  # a gain design's parameters are its start's weights
            row[f"w_{name}"] = (math.nan if gain_record is not None
                                else t.params.get(f"w_{name}", math.nan))
        row["weighting"] = "gain" if gain_record is not None else "bryson"
        row[DESIGN_GAIN] = "" if gain_record is None else json.dumps(gain_record)
        obj = trial_objectives(t, mode)
        for k in OBJECTIVES:
            row[k] = obj.get(k, math.nan)
        if mode == "penalty":
            row["score"] = obj.get("score", math.nan)
        linear = is_feasible(t)
        verdict = verdicts.get(t.number)
        row["feasible"] = linear and (verdict is None or verdict.passes)
        x90 = t.user_attrs.get("x90", {})
        for v in VARIABLES:
            row[f"x90_{v}"] = x90.get(v, math.nan)
        row["fail_reason"] = t.user_attrs.get("fail_reason", "")
        start = t.user_attrs.get("refined_from")
        row["refined_from"] = int(start) if isinstance(start, int | float) else pd.NA
        row["refine_kind"] = str(t.user_attrs.get("refine_kind", ""))
        row["evaluations"] = int(t.user_attrs.get("evaluations", 1))
        gain = t.user_attrs.get("gain", {})
        for k in GAIN_COLUMNS:
            row[k] = gain.get(k, math.nan)
        robust = t.user_attrs.get("robust", {})
        for k in ROBUST_COLUMNS:
            row[k] = robust.get(k, math.nan)
        row["linear_feasible"] = linear
        row["verified"] = "" if verdict is None else ("pass" if verdict.passes else "fail")
        row["verify_reasons"] = "" if verdict is None else "; ".join(verdict.reasons)
        if conditions:
            _condition_cells(row, t, conditions)
        rows.append(row)
    columns = ["number", "state", *[f"w_{n}" for n in TABLE3_VARIABLES], *WEIGHTING_COLUMNS,
               *OBJECTIVES,
               *(["score"] if mode == "penalty" else []), "feasible",
               *[f"x90_{v}" for v in VARIABLES], "fail_reason", *REFINE_COLUMNS,
               *GAIN_COLUMNS, *ROBUST_COLUMNS, *VERIFY_COLUMNS, *condition_columns(conditions)]
    return pd.DataFrame(rows, columns=columns)


def study_conditions(study: optuna.Study) -> tuple[str, ...]:
    """The operating conditions a study was made on (the nominal first), from its stored
    model; empty for a nominal study."""
    model = study.user_attrs.get("model")
    names = model.get("conditions") if isinstance(model, dict) else None
    return tuple(str(n) for n in names) if isinstance(names, list) else ()


def condition_columns(conditions: tuple[str, ...]) -> list[str]:
    """The columns :func:`trials_frame` adds for a study with operating conditions:
    ``worst_comfort, worst_handling, worst_force`` (the condition where each objective is
    worst), then ``<condition>:x90_<variable>`` for every condition and Table 3 variable."""
    if not conditions:
        return []
    return [*(f"worst_{k}" for k in OBJECTIVES),
            *(f"{c}:x90_{v}" for c in conditions for v in TABLE3_VARIABLES)]


def _condition_cells(row: dict[str, Any], t: FrozenTrial, conditions: tuple[str, ...]
                     ) -> None:
    worst = t.user_attrs.get("worst_condition", {})
    per = t.user_attrs.get("x90_conditions", {})
    for k in OBJECTIVES:
        row[f"worst_{k}"] = str(worst.get(k, ""))
    for c in conditions:
        x90 = per.get(c, {})
        for v in TABLE3_VARIABLES:
            row[f"{c}:x90_{v}"] = x90.get(v, math.nan)


def row_weights(row: pd.Series) -> Weights:
    """The ten weights of a row of :func:`trials_frame` (columns ``w_<name>``).

    Raises
    ------
    StudyError
        The row is a gain design (:func:`row_design` gives it).
    """
    if row.get("weighting", "bryson") == "gain":
        raise StudyError(f"trial {row['number']} is a gain design: it has no ten weights")
    return Weights(**{n: float(row[f"w_{n}"]) for n in TABLE3_VARIABLES})


def row_design(row: pd.Series) -> DesignSpec:
    """The design of a row of :func:`trials_frame`: its ten weights, or its gain (columns
    ``weighting`` and ``design_gain``).

    Raises
    ------
    StudyError
        A gain row whose record is not valid.
    """
    if row.get("weighting", "bryson") != "gain":
        return row_weights(row)
    try:
        return GainSpec.from_record(json.loads(str(row[DESIGN_GAIN])))
    except ValueError as exc:  # json.JSONDecodeError is a ValueError
        raise StudyError(f"trial {row['number']}: its design_gain is not valid ({exc})"
                         ) from None


def best_feasible_weights(trials: pd.DataFrame, n: int) -> list[Weights]:
    """The weights of the ``n`` feasible rows of least comfort that are Bryson designs,
    best first."""
    feas = trials[trials["feasible"]]
    if "weighting" in feas:
        feas = feas[feas["weighting"] != "gain"]
    return [row_weights(r) for _, r in feas.nsmallest(n, "comfort").iterrows()]


def best_feasible_designs(trials: pd.DataFrame, n: int) -> list[DesignSpec]:
    """The designs of the ``n`` feasible rows of least comfort, best first."""
    return [row_design(r) for _, r in trials[trials["feasible"]].nsmallest(
        n, "comfort").iterrows()]


def pareto_frame(trials: pd.DataFrame) -> pd.DataFrame:
    """The feasible, non-dominated rows of :func:`trials_frame` in comfort, handling and
    force, sorted by comfort."""
    feas = trials[trials["feasible"]]
    if feas.empty:
        return feas.copy()
    mask = pareto_mask(feas[list(OBJECTIVES)].to_numpy())
    return feas[mask].sort_values("comfort", kind="stable").reset_index(drop=True)


def unverified_note(study: optuna.Study, pareto: pd.DataFrame) -> str | None:
    """A line saying how many rows of ``pareto`` (:func:`pareto_frame` of ``study``) have no
    time-domain verdict (``verified`` empty: feasible in the linear model only) and what
    would verify them; None when every row has one (or there is no row)."""
    n = int((pareto["verified"] == "").sum()) if len(pareto) else 0
    if n == 0:
        return None
    mode = study.user_attrs.get("mode", "pareto" if len(study.directions) == 3 else "penalty")
    if mode != "pareto" or study_conditions(study):
        how = ("the time-domain verification runs on a --mode pareto study of a nominal "
               "scenario only; `halfcar-tune verify --study-name S --trial N` checks one")
    else:
        how = ("a run that was stopped or made with --no-verify; `halfcar-tune run` on the "
               "study with the verification on verifies them")
    return (f"{n} of {len(pareto)} rows of pareto.csv are not verified in time domain "
            f"(verified empty: feasible in the linear model only; {how})")
