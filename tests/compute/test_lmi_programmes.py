"""The LMI programmes of the bound, built by name over one variance-cap builder (no solve)."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from halfcar_tune.compute import lmi
from halfcar_tune.compute.evaluate import make_design
from halfcar_tune.model.scenario import TABLE3_VARIABLES

FORCES = ("f1", "f2")


def _kinds(problem: cp.Problem) -> list[str]:
    return [type(c).__name__ for c in problem.constraints]


def test_each_programme_caps_what_it_says(plant) -> None:
    model, limits = lmi.bound_model(plant), plant.scenario.limits
    others = [v for v in TABLE3_VARIABLES if v not in ("xp1_acc", "xp2_acc")]
    # the covariance inequality and X >= margin I, then one cap per variable in Table 3 order
    base = ["PSD", "PSD"]
    feas, _ = lmi._feasibility_programme(model, limits)
    assert _kinds(feas) == base + ["PSD" if v in FORCES else "Inequality" for v in others]
    dropped, _ = lmi._feasibility_programme(model, limits, drop="f1")
    assert len(dropped.constraints) == len(feas.constraints) - 1
    comfort, _ = lmi._comfort_programme(model, limits, tighten=1e-4)
    assert _kinds(comfort) == base + ["PSD" if v in FORCES else "Inequality"
                                      for v in TABLE3_VARIABLES]
    least, _ = lmi._least_value_programme(model, limits, "f1")
    assert _kinds(least) == _kinds(comfort)
    for p in (feas, comfort, least):
        assert isinstance(p.objective, cp.Minimize) and p.objective.args[0].size == 1


def test_the_caps_read_x90_over_the_limit_squared(plant) -> None:
    """At the scaled covariance of the Table 5 ADM design, each cap's variance expression is
    that design's (x90 / limit)^2 on the bound model (Lyapunov), to 1e-9."""
    model, limits = lmi.bound_model(plant), plant.scenario.limits
    prog = lmi._lmi(model, limits)
    n = model.A.shape[0]
    K = np.zeros((2, n))
    K[:, :12] = -make_design(plant, "adm").K  # u = K z
    X = lmi.lyap_balanced(model.A + model.B @ K, model.W * np.outer(model.E, model.E))
    t, f = prog.scales[:n], prog.scales[n:]
    Xs = X / t[:, None] / t[None, :]
    Ks = K * t[None, :] / f[:, None]
    prog.X.value = 0.5 * (Xs + Xs.T)
    prog.Y.value = Ks @ Xs
    ratio = lmi.bound_model_x90(model, K)[:len(TABLE3_VARIABLES)] / np.array(
        [getattr(limits, v) for v in TABLE3_VARIABLES])
    for i, v in enumerate(TABLE3_VARIABLES):
        c, d = prog.rows[v]
        if v in FORCES:
            y = d @ prog.Y.value  # the Schur block's off-diagonal row
            variance = float(y @ np.linalg.solve(prog.X.value, y))
        else:
            variance = float((c @ prog.X @ c).value)
            assert isinstance(prog.variance_at_most(v, 1.0), cp.constraints.Inequality)
        assert variance == pytest.approx(ratio[i] ** 2, rel=1e-9), v
    assert isinstance(prog.variance_at_most("f1", 1.0), cp.constraints.PSD)
