"""Local refinement with exact gradients: the closed-form problem, the fallback to forward
differences, the evaluation count, and the first refinement task of a study against forward
differences."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray
from optuna.distributions import FloatDistribution

from halfcar_tune.compute.evaluate import prepare
from halfcar_tune.errors import EvaluationError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.engine.refine import RefineTask, run_task
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.problem.local_solve import (
    EXACT_GRADIENT_COST,
    MAX_ITERATIONS,
    local_solve,
)
from halfcar_tune.study.problem.objectives import MeasureSensitivity, TrialMeasures
from tests.study.test_refine import _toy

BOUNDS = [(-3.0, 3.0)] * 10


def _toy_jacobian(x: NDArray[np.float64]) -> MeasureSensitivity:
    """The exact derivatives of :func:`tests.study.test_refine._toy`."""
    m = _toy(x)
    e = np.eye(10)
    return MeasureSensitivity(
        parts=dict(m.parts),
        parts_jacobian={"comfort": np.stack([2 * (x[0] - 1) * e[0], 2 * (x[1] + 1) * e[1]]),
                        "handling": np.zeros((2, 10)),
                        "force": np.stack([x[0] / 2 * e[0], x[1] / 2 * e[1]])},
        constraints=dict(m.constraints),
        constraints_jacobian=np.stack([e[2] if v == "x" else np.zeros(10)
                                       for v in m.constraints]))


class _Counting:
    """``_toy`` that counts its calls."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, x: NDArray[np.float64]) -> TrialMeasures:
        self.calls += 1
        return _toy(x)


def test_exact_gradients_reach_the_closed_form_optimum_and_are_counted() -> None:
    """The optima of test_refine's closed-form problem, with exact gradients: unconstrained
    0.1 at (1, -1), with force <= 0.0625 0.35 at (0.5, -0.5); ``evaluations`` counts the
    distinct points measured plus EXACT_GRADIENT_COST per exact gradient."""
    x0 = np.zeros(10)
    toy = _Counting()
    free = local_solve(toy, x0, BOUNDS, "comfort", {}, max_iterations=50,
                       jacobian=_toy_jacobian)
    assert free.x is not None and free.value == pytest.approx(0.1, abs=1e-6)
    assert free.x[:2] == pytest.approx([1.0, -1.0], abs=1e-3)
    assert free.gradients > 0
    assert free.evaluations == toy.calls + EXACT_GRADIENT_COST * free.gradients
    capped = local_solve(_toy, x0, BOUNDS, "comfort", {"force": 0.0625}, max_iterations=50,
                         jacobian=_toy_jacobian)
    assert capped.x is not None and capped.value == pytest.approx(0.35, abs=1e-5)
    assert max(capped.x[0] ** 2, capped.x[1] ** 2) / 4 <= 0.0625 + 1e-12


def test_forward_differences_where_the_exact_routine_raises_or_disagrees() -> None:
    """A Jacobian routine that raises, returns None, gives other constraints or other values
    is not used: the solve is the forward-difference one, point for point."""
    x0 = np.zeros(10)
    fd = local_solve(_toy, x0, BOUNDS, "comfort", {}, max_iterations=30)

    def raises(x: NDArray[np.float64]) -> MeasureSensitivity:
        raise EvaluationError("ill-conditioned")

    def other_constraints(x: NDArray[np.float64]) -> MeasureSensitivity:
        s = _toy_jacobian(x)
        return MeasureSensitivity(s.parts, s.parts_jacobian,
                                  {**s.constraints, "stability": -1.0},
                                  np.vstack([s.constraints_jacobian, np.zeros(10)]))

    def other_values(x: NDArray[np.float64]) -> MeasureSensitivity:
        s = _toy_jacobian(x)
        return MeasureSensitivity({**s.parts, "comfort": tuple(v * (1 + 1e-5) for v in
                                                               s.parts["comfort"])},
                                  s.parts_jacobian, s.constraints, s.constraints_jacobian)

    for jac in (raises, lambda x: None, other_constraints, other_values):
        r = local_solve(_toy, x0, BOUNDS, "comfort", {}, max_iterations=30, jacobian=jac)
        assert r.gradients == 0
        assert r.evaluations == fd.evaluations and r.value == fd.value
        assert r.x is not None and fd.x is not None and np.array_equal(r.x, fd.x)


def _first_task(scenario: str) -> tuple[dict[str, float] | None, int, dict[str, float] | None,
                                         int, float]:
    """The first refinement task of a study (comfort under the Table 3 limits alone, 30
    iterations) from Table 5's ADM design, with forward differences and with exact
    gradients: ``(fd params, fd evaluations, exact params, exact evaluations, start
    comfort)``."""
    plant = prepare(scenario)
    w0 = plant.scenario.weights
    task = RefineTask(key="comfort@0", kind="comfort", start=0,
                      params={f"w_{n}": getattr(w0, n) for n in TABLE3_VARIABLES},
                      iterations=MAX_ITERATIONS)
    dists = {f"w_{n}": FloatDistribution(1e-3, 1e3, log=True) for n in TABLE3_VARIABLES}
    fd, n_fd = run_task(plant, "adm", "raw", task, dists, exact=False)
    ex, n_ex = run_task(plant, "adm", "raw", task, dists)
    return fd, n_fd, ex, n_ex, objectives.measure(plant, "adm", w0).comfort


def _comfort(scenario: str, params: dict[str, float] | None) -> float:
    assert params is not None
    m = objectives.measure(prepare(scenario), "adm",
                           Weights(**{n: params[f"w_{n}"] for n in TABLE3_VARIABLES}))
    assert m.feasible
    return m.comfort


def test_first_task_is_at_least_as_good_with_a_third_of_the_evaluations() -> None:
    """paper: min comfort under the limits from Table 5 (0.4605) reaches the same optimum
    either way (without the buildability limits: forward differences 0.0343676 in 354
    evaluations, exact 0.0343670 in 114; with them, about 0.320)."""
    fd, n_fd, ex, n_ex, start = _first_task("paper")
    c_fd, c_ex = _comfort("paper", fd), _comfort("paper", ex)
    assert c_ex < 0.75 * start
    # the same local optimum: which of the two ends a few 1e-5 lower is the path's (SLSQP's
    # tolerance), not the gradient's
    assert c_ex <= c_fd * (1 + 1e-4)
    assert n_ex < 0.4 * n_fd


def test_first_robust_task_matches_forward_differences() -> None:
    """paper-robust: both stop at the 30-iteration cap on slightly different paths
    (measured: forward differences 0.2235611, exact 0.2235890 in about a third of the
    evaluations, 1.25e-4 relative apart, since the restoration point helps the forward
    differences' path too; before it, forward differences reached 0.2235852)."""
    fd, n_fd, ex, n_ex, start = _first_task("paper-robust")
    c_fd, c_ex = _comfort("paper-robust", fd), _comfort("paper-robust", ex)
    assert c_ex < 0.5 * start
    assert c_ex == pytest.approx(c_fd, rel=2e-4)
    assert n_ex < 0.4 * n_fd
