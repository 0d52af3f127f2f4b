"""halfcar-tune: automated LQR weight search for a half-car active suspension.

The public API: :func:`evaluate` (x90 of every response of one design),
:func:`evaluate_robust` (one design on every operating condition of a scenario with
``[[conditions]]``), :func:`verify` (a design in time domain with the car's nonlinearities)
and, for the search, :func:`tune` and :func:`problem` (the search problem as a black box
for other optimisers; both imported on first use, so that
``import halfcar_tune`` stays light); for an exported controller, :func:`load_controller`
and :func:`control_systems` (python-control's systems of plant, controller and loop). Layers,
bottom up: :mod:`halfcar_tune.model` (vehicle, road, scenarios), :mod:`halfcar_tune.compute`
(designs, covariance, simulation), :mod:`halfcar_tune.study` (orchestration),
:mod:`halfcar_tune.output` (reports) and :mod:`halfcar_tune.cli`.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    # One BLAS thread per process (unless the user sets these first): the matrices are 24 x
    # 24, where BLAS threads cost about 30 % more CPU for nothing and make --jobs workers
    # contend for the cores. Effective when numpy is not imported yet (the CLI, workers).
    os.environ.setdefault(_var, "1")

from typing import TYPE_CHECKING, Any  # noqa: E402

from halfcar_tune.compute.evaluate import evaluate  # noqa: E402
from halfcar_tune.compute.robust import evaluate_robust  # noqa: E402
from halfcar_tune.errors import (  # noqa: E402
    DesignError,
    EvaluationError,
    HalfcarError,
    ParameterError,
    ScenarioError,
    SolverError,
    StudyError,
)

__all__ = [
    "DesignError",
    "EvaluationError",
    "HalfcarError",
    "ParameterError",
    "ScenarioError",
    "SearchProblem",
    "SolverError",
    "StudyError",
    "TuneResult",
    "control_systems",
    "evaluate",
    "evaluate_lqg",
    "evaluate_robust",
    "load_controller",
    "lqg_design",
    "problem",
    "sample_plant",
    "tune",
    "verify",
]
__version__ = "0.1.0"

if TYPE_CHECKING:
    from halfcar_tune.compute.lqg import lqg_design
    from halfcar_tune.compute.lqg_statistics import evaluate_lqg
    from halfcar_tune.compute.sampled import sample_plant
    from halfcar_tune.output.control_systems import control_systems
    from halfcar_tune.output.controller_read import load_controller
    from halfcar_tune.study.engine.search import TuneResult, tune
    from halfcar_tune.study.problem.search_problem import SearchProblem, problem
    from halfcar_tune.study.verification.verify import verify


def __getattr__(name: str) -> Any:
    if name in ("tune", "TuneResult"):
        from halfcar_tune.study.engine import search

        return getattr(search, name)
    if name == "lqg_design":
        from halfcar_tune.compute.lqg import lqg_design

        return lqg_design
    if name == "evaluate_lqg":
        from halfcar_tune.compute.lqg_statistics import evaluate_lqg

        return evaluate_lqg
    if name == "sample_plant":
        from halfcar_tune.compute import sampled

        return sampled.sample_plant
    if name == "verify":  # imported on first use: the simulator pulls in numba
        from halfcar_tune.study.verification.verify import verify

        return verify
    if name == "control_systems":  # python-control's systems of an export
        from halfcar_tune.output.control_systems import control_systems

        return control_systems
    if name == "load_controller":
        from halfcar_tune.output.controller_read import load_controller

        return load_controller
    if name in ("problem", "SearchProblem"):
        from halfcar_tune.study.problem import search_problem as _problem

        return getattr(_problem, name)
    raise AttributeError(f"module 'halfcar_tune' has no attribute {name!r}")
