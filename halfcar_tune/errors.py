"""The exception hierarchy of halfcar-tune.

Every error that a user can cause (a bad scenario file, a bad option, weights for which no
design exists) is a :class:`HalfcarError`. The command-line interface prints such an error on
one line and exits with status 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = [
    "DesignError",
    "EvaluationError",
    "HalfcarError",
    "OutputError",
    "ParameterError",
    "ScenarioError",
    "SolverError",
    "StudyError",
]


class HalfcarError(Exception):
    """Base class of every error a user of halfcar-tune can cause."""


class ParameterError(HalfcarError, ValueError):
    """A physical parameter or option has an invalid value or type.

    The message always names the offending field.
    """


class ScenarioError(HalfcarError):
    """A scenario file cannot be found, parsed, or holds an invalid entry."""


class DesignError(HalfcarError):
    """An LQR design cannot be computed for the given weights (Riccati failure, R not positive
    definite, Q not positive semidefinite, or an unstabilisable plant)."""


class EvaluationError(HalfcarError):
    """A closed loop cannot be evaluated (unstable, or a singular covariance equation)."""


class SolverError(HalfcarError):
    """A convex solver did not return an optimal solution."""


class StudyError(HalfcarError):
    """A study cannot be created, opened, or continued as asked."""


class OutputError(HalfcarError):
    """An output file (report, plot, table) cannot be written; the message names the file and
    the reason (a full disk, a missing permission)."""
