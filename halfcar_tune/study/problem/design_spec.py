"""What a stored trial's design is: its ten Bryson weights, or a gain with its matched weights.

A sampled or weight-refined trial is its parameters ``w_<name>`` (Bryson's rule on the
paper's ten weights). A trial of the gain refinement
(:mod:`~halfcar_tune.study.engine.gain_refine`) keeps its start's weights as parameters (the
sampler's space) and is the gain in its attribute ``design_gain`` (``K`` and the force
weight ``R`` of its matched weighting). Every reader of a trial's design goes through
:func:`trial_spec`, which checks what it reads (a study is shared data).
"""

from __future__ import annotations

from typing import Any

from optuna.trial import FrozenTrial

from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.errors import StudyError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights

__all__ = ["DESIGN_GAIN", "DesignSpec", "as_state_feedback", "gain_record_spec",
           "is_gain_trial", "trial_spec", "weighting_name"]

DesignSpec = Weights | GainSpec
"""A design as the search stores it."""
DESIGN_GAIN = "design_gain"
"""The trial attribute of a gain design (:meth:`GainSpec.to_record`)."""


def is_gain_trial(t: FrozenTrial) -> bool:
    """Whether the trial is a gain design (its parameters are its start's weights)."""
    return DESIGN_GAIN in t.user_attrs


def trial_spec(t: FrozenTrial) -> DesignSpec:
    """The design of a stored trial.

    Raises
    ------
    StudyError
        The trial has neither all ten weights nor a valid gain record (the message names
        the trial).
    """
    record: Any = t.user_attrs.get(DESIGN_GAIN)
    if record is not None:
        return gain_record_spec(record, f"trial {t.number}")
    try:
        return Weights(**{n: float(t.params[f"w_{n}"]) for n in TABLE3_VARIABLES})
    except (KeyError, TypeError, ValueError):
        raise StudyError(f"trial {t.number} has no weights") from None


def gain_record_spec(record: Any, where: str) -> GainSpec:
    """The gain design of a ``design_gain`` record, checked (:meth:`GainSpec.from_record`).

    Raises
    ------
    StudyError
        The record is not valid (the message names ``where`` it comes from).
    """
    try:
        return GainSpec.from_record(record)
    except ValueError as exc:
        raise StudyError(f"{where}: its design_gain is not valid ({exc})") from None


def as_state_feedback(spec: DesignSpec) -> DesignSpec:
    """The design as a continuous state feedback, for the tables' "the same weights as state
    feedback" (the cost of the sensors and the sampling): ten weights stay as they are; an
    LQG regulator gain is applied to the whole plant state (its columns over the plant's
    states: the regulated state's actuator forces, with a lag, get no gain)."""
    if isinstance(spec, GainSpec) and spec.controller == "lqg":
        return GainSpec(spec.K[:, :12], spec.R)
    return spec


def weighting_name(spec: DesignSpec) -> str:
    """``bryson`` (ten diagonal weights) or ``gain`` (a gain and its matched weighting)."""
    return "gain" if isinstance(spec, GainSpec) else "bryson"
