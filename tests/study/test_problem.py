"""The search problem as a public object: the same numbers, box and constraints as ``run``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import optuna
import pytest
from optuna.distributions import FloatDistribution
from optuna.trial import TrialState

import halfcar_tune
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.scenario import TABLE3_VARIABLES
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.search_problem import SearchProblem

REL = 1e-12
"""``evaluate_weights`` with ``batched=False`` against the stored trials (the same call:
equal to the last bit)."""
REL_LOG = 1e-10
"""``evaluate`` (``log10`` weights) with ``batched=False``: ``10 ** log10(w)`` is ``w`` to an
ulp or so, which a design near the box's edge amplifies (measured 5e-12)."""
REL_BATCHED = 1e-9
"""``batched=True`` against the stored trials (measured 7e-11 at most)."""


def _log10_params(t: optuna.trial.FrozenTrial) -> list[float]:
    return [math.log10(t.params[f"w_{n}"]) for n in TABLE3_VARIABLES]


def _assert_matches_stored(study: optuna.Study, p: SearchProblem, rel: float, *,
                           log10: bool = True) -> None:
    done = [t for t in study.trials if t.state == TrialState.COMPLETE]
    before = p.evaluations
    if log10:
        F, G = p.evaluate(np.array([_log10_params(t) for t in done]))
    else:
        F, G = p.evaluate_weights(np.array([[t.params[f"w_{n}"] for n in TABLE3_VARIABLES]
                                            for t in done]))
    assert p.evaluations == before + len(done)
    assert F.shape == (len(done), 3) and G.shape == (len(done), p.n_constr)
    for t, f, g in zip(done, F, G, strict=True):
        np.testing.assert_allclose(f, t.values, rtol=rel, atol=0)
        assert list(t.constraints) == list(p.constraint_names)
        stored = np.array(list(t.constraints.values()))
        # a constraint near 0 is a difference of near-equal numbers: relative to x90 / limit;
        # the squared step force doubles the relative error of a steady-state solve
        assert np.all(np.abs(g - stored) <= 4 * rel * (1 + np.abs(stored))), (g, stored)


@pytest.fixture(scope="module")
def nominal_study(tmp_path_factory: pytest.TempPathFactory) -> optuna.Study:
    url = f"sqlite:///{tmp_path_factory.mktemp('problem') / 's.db'}"
    return tune(40, storage=url, study_name="problem", refine=False, seed=3).study


def test_public_and_shape() -> None:
    p = halfcar_tune.problem()
    assert "problem" in halfcar_tune.__all__ and isinstance(p, halfcar_tune.SearchProblem)
    # Table 3's ten limits, the default scenario's eleven buildability limits, then its four
    # robustness constraints (disk margin, time constant, gain cases' decay, saturated cases')
    assert (p.n_var, p.n_obj, p.n_constr) == (10, 3, 25)
    assert p.constraint_names[:10] == TABLE3_VARIABLES
    assert p.constraint_names[21:] == ("disk_margin", "time_constant", "gain_stability",
                                       "saturated_stability")
    assert p.names == TABLE3_VARIABLES and p.objectives == ("comfort", "handling", "force")
    assert p.xl.tolist() == [-3.0] * 10 and p.xu.tolist() == [3.0] * 10
    with pytest.raises(ParameterError, match="method"):
        halfcar_tune.problem(method="passive")
    with pytest.raises(ParameterError, match="comfort"):
        halfcar_tune.problem(comfort="iso")
    with pytest.raises(ParameterError, match=r"\(designs, 10\)"):
        p.evaluate(np.zeros(10))


def test_evaluate_is_what_run_stores(nominal_study: optuna.Study) -> None:
    """Every complete trial of a 40-trial study (the warm start and NSGA-II samples):
    objectives and the ten constraints, in ``run``'s order: exact one by one from the
    weights, to 1e-10 from their ``log10`` and to 1e-9 batched."""
    exact = halfcar_tune.problem(batched=False)
    _assert_matches_stored(nominal_study, exact, REL, log10=False)
    _assert_matches_stored(nominal_study, exact, REL_LOG)
    _assert_matches_stored(nominal_study, halfcar_tune.problem(), REL_BATCHED)
    _assert_matches_stored(nominal_study, halfcar_tune.problem(), REL_BATCHED, log10=False)


def test_box_is_the_studys(nominal_study: optuna.Study, tmp_path: Path) -> None:
    p = halfcar_tune.problem()
    for t in nominal_study.trials:
        assert t.distributions == p.distributions
    for n, lo, hi in zip(p.names, p.xl, p.xu, strict=True):
        d = nominal_study.trials[0].distributions[f"w_{n}"]
        assert isinstance(d, FloatDistribution) and d.log
        assert (lo, hi) == (math.log10(d.low), math.log10(d.high))
    # a scenario's [search.bounds] is the box, as run searches it
    text = (Path(halfcar_tune.__file__).parent / "scenarios" / "paper.toml").read_text()
    box = tmp_path / "box.toml"
    box.write_text(text.replace('name = "paper"', 'name = "box"')
                   + "\n[search.bounds]\nxp1 = [0.5, 2.0]\nf2 = [1.0, 10.0]\n")
    q = halfcar_tune.problem(str(box))
    i, j = TABLE3_VARIABLES.index("xp1"), TABLE3_VARIABLES.index("f2")
    assert (q.xl[i], q.xu[i]) == (math.log10(0.5), math.log10(2.0))
    assert (q.xl[j], q.xu[j]) == (0.0, 1.0)
    assert sum(q.xl == -3.0) == 8 and sum(q.xu == 3.0) == 8
    study = tune(8, str(box), storage=f"sqlite:///{tmp_path / 'b.db'}", refine=False).study
    assert all(t.distributions == q.distributions for t in study.trials)


@pytest.mark.parametrize("batched", [True, False])
def test_failed_design_is_inf_and_infeasible(batched: bool) -> None:
    """A zero force weight (``log10 = -inf``) has no Riccati solution (``run`` stores a
    FAIL trial): inf objectives and constraints, the other rows measured as alone."""
    p = halfcar_tune.problem(batched=batched)
    X = np.zeros((3, 10))
    X[1, TABLE3_VARIABLES.index("f1")] = -np.inf
    F, G = p.evaluate(X)
    assert np.all(np.isinf(F[1])) and np.all(G[1] > 0) and np.all(np.isinf(G[1]))
    F0, G0 = p.evaluate(X[:1])
    np.testing.assert_allclose(F[[0, 2]], np.vstack([F0, F0]), rtol=1e-9)
    np.testing.assert_allclose(G[[0, 2]], np.vstack([G0, G0]), rtol=1e-9, atol=1e-12)
    assert p.evaluations == 4


def test_robust_scenario(tmp_path: Path) -> None:
    """paper-robust: 12 conditions x 10 constraints, named as ``run`` stores them."""
    url = f"sqlite:///{tmp_path / 'r.db'}"
    study = tune(12, "paper-robust", storage=url, study_name="r", refine=False).study
    p = halfcar_tune.problem("paper-robust", batched=False)
    assert p.n_constr == 120 and p.constraint_names[0].endswith(":x")
    _assert_matches_stored(study, p, REL, log10=False)
    _assert_matches_stored(study, p, REL_LOG)


def test_to_pymoo(nominal_study: optuna.Study) -> None:
    pytest.importorskip("pymoo")
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize

    p = halfcar_tune.problem()
    pp = p.to_pymoo()
    assert (pp.n_var, pp.n_obj, pp.n_ieq_constr) == (10, 3, 25)
    np.testing.assert_array_equal(pp.xl, p.xl)
    t = next(t for t in nominal_study.trials if t.state == TrialState.COMPLETE)
    out = pp.evaluate(np.array([_log10_params(t)]), return_as_dictionary=True)
    np.testing.assert_allclose(out["F"][0], t.values, rtol=REL_BATCHED)
    res = minimize(pp, NSGA2(pop_size=12), ("n_gen", 2), seed=1, verbose=False)
    # (two generations of 12 may find nothing feasible under the buildability limits)
    assert p.evaluations == 1 + 24 and res.pop is not None and len(res.pop) == 12


def test_to_pymoo_without_pymoo(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "pymoo", None)
    monkeypatch.setitem(sys.modules, "pymoo.core.problem", None)
    with pytest.raises(ImportError, match="pymoo"):
        halfcar_tune.problem().to_pymoo()
