"""Exact derivatives of the x90 and of the trial measures against central finite differences.

Reference: central differences of the evaluation itself (design and covariance redone at
``x +- h e_i`` in ``log10`` weight, ``h = 1e-5``). Their error is a truncation error
(``h^2 / 6`` times the third derivative, about 1e-10 of the gradient) plus the evaluation's
rounding divided by ``h``: about 1e-12 to 3e-11 of the value ``f`` (eigen-decompositions of
the Hamiltonian and of the closed loop), so 1e-7 to 3e-6 of ``f`` per decade. On most rows
that is 1e-7 to 3e-6 of the gradient (measured; the difference between exact and central
falls as ``1/h`` down to ``h = 1e-4``, so it is the differences' error); on a response that
barely moves with the weights (a gradient 1e-4 of its value, such as an axle's displacement
at some points) it is more of the gradient. So a row passes when ``|exact - central| <=
JAC_RTOL max|row| + NOISE |f| / h`` entry by entry: :data:`JAC_RTOL` = 1e-5 relative to the
row's largest entry (three times the worst seen on a gradient of ordinary size), and the
rounding allowance :data:`NOISE` = 1e-11 of the value. A gain derivative off by 1e-4
relative fails it (:func:`test_the_comparison_sees_a_small_error`), and so does every wrong
term tried while writing the formulas.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import scipy.linalg as sla
from numpy.typing import NDArray

from halfcar_tune.compute import sensitivity
from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import Plant, evaluate_design, make_design, prepare
from halfcar_tune.compute.riccati import LqrProblem
from halfcar_tune.compute.robust import RobustPlant, evaluate_robust_design, prepare_robust
from halfcar_tune.compute.sensitivity import gain_sensitivity, x90_sensitivity
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.problem.objectives import OBJECTIVES, measure, measure_sensitivity
from halfcar_tune.study.problem.robustness_terms import SCREEN, is_robust_constraint

H = 1e-5
"""Central-difference step in ``log10`` weight."""
JAC_RTOL = 1e-5
"""Largest ``|exact - central difference|`` over a row, relative to the row's largest entry
(see the module docstring)."""
NOISE = 1e-11
"""The evaluation's relative rounding allowed for in the central differences (their error
from it is ``NOISE |f| / H``)."""
TABLE5 = np.log10([1.0, 1.0, 1.0, 6.0, 1.0, 3.0, 1.0, 2.0, 1.0, 8.0])


def _points(seeds: tuple[int, ...]) -> list[tuple[str, NDArray[np.float64]]]:
    """Table 5 and one uniform point of the box [-3, 3]^10 (log10 weights) per seed."""
    return [("table5", TABLE5), *((f"seed{s}", np.random.default_rng(s).uniform(-3, 3, 10))
                                  for s in seeds)]


def _weights(x: NDArray[np.float64]) -> Weights:
    return Weights(**{n: float(10.0 ** v) for n, v in zip(TABLE3_VARIABLES, x, strict=True)})


def _x90(plant: Plant | RobustPlant, method: str, x: NDArray[np.float64]
         ) -> NDArray[np.float64]:
    """(conditions, 16) x90 by the evaluation."""
    if isinstance(plant, RobustPlant):
        ev = evaluate_robust_design(plant, make_design(plant.nominal, method, _weights(x)))
        return np.array([[x90[v] for v in VARIABLES] for x90 in ev.x90])
    e = evaluate_design(plant, make_design(plant, method, _weights(x)))
    return np.array([[e.x90[v] for v in VARIABLES]])


def _central(f: Callable[[NDArray[np.float64]], NDArray[np.float64]],
             x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Central differences of ``f`` at ``x``, the direction on the last axis."""
    return np.stack([(f(x + H * e) - f(x - H * e)) / (2 * H) for e in np.eye(x.size)],
                    axis=-1)


def _excess(exact: NDArray[np.float64], fd: NDArray[np.float64],
            value: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per row (the direction on the last axis), the largest ``|exact - fd|`` in units of
    the tolerance ``JAC_RTOL max|fd row| + NOISE |value| / H``: a row passes at <= 1."""
    tol = JAC_RTOL * np.abs(fd).max(axis=-1) + NOISE * np.abs(value) / H
    return np.abs(exact - fd).max(axis=-1) / np.where(tol > 0, tol, 1e-300)


@pytest.fixture(scope="module")
def robust() -> RobustPlant:
    return prepare_robust("paper-robust")


@pytest.mark.parametrize("method", ["adm", "cm"])
@pytest.mark.parametrize(("label", "x"), _points((0, 1, 2)))
def test_x90_jacobian_equals_central_differences(plant: Plant, method: str, label: str,
                                                 x: NDArray[np.float64]) -> None:
    s = x90_sensitivity(plant, method, _weights(x))
    assert s.names == ("nominal",)
    assert s.x90 == pytest.approx(_x90(plant, method, x), rel=1e-12, abs=0)
    fd = _central(lambda y: _x90(plant, method, y), x)
    err = _excess(s.jacobian, fd, s.x90)
    assert err.max() <= 1.0, (label, VARIABLES[int(err.argmax())], err.max())
    if method == "cm":  # cm ignores the acceleration weights
        assert not s.jacobian[..., 6:8].any() and not s.gain_jacobian[6:8].any()


@pytest.mark.parametrize("method", ["adm", "cm"])
@pytest.mark.parametrize(("label", "x"), _points((0, 1)))
def test_robust_x90_jacobian_equals_central_differences(
        robust: RobustPlant, method: str, label: str, x: NDArray[np.float64]) -> None:
    """paper-robust: the gain made once on the nominal plant, the covariance sensitivity on
    each of the twelve conditions."""
    s = x90_sensitivity(robust, method, _weights(x))
    assert s.names == robust.names and s.jacobian.shape == (12, len(VARIABLES), 10)
    assert s.x90 == pytest.approx(_x90(robust, method, x), rel=1e-10, abs=0)
    fd = _central(lambda y: _x90(robust, method, y), x)
    err = _excess(s.jacobian, fd, s.x90)
    worst = np.unravel_index(int(err.argmax()), err.shape)
    assert err.max() <= 1.0, (label, robust.names[worst[0]], VARIABLES[worst[1]], err.max())


def test_without_wk_the_other_rows_are_the_same(plant: Plant) -> None:
    w = _weights(np.random.default_rng(3).uniform(-3, 3, 10))
    full = x90_sensitivity(plant, "adm", w)
    part = x90_sensitivity(plant, "adm", w, wk=False)
    wk = [VARIABLES.index(v) for v in ("xp1_acc_wk", "xp2_acc_wk")]
    rest = [j for j in range(len(VARIABLES)) if j not in wk]
    assert np.isnan(part.jacobian[:, wk]).all()
    assert part.jacobian[:, rest] == pytest.approx(full.jacobian[:, rest], rel=1e-13, abs=0)
    assert np.array_equal(part.x90, full.x90)


def test_the_comparison_sees_a_small_error(plant: Plant, monkeypatch: pytest.MonkeyPatch
                                           ) -> None:
    """The test can fail: a gain derivative off by 1e-4 relative (a far smaller slip than any
    wrong term of the formulas) puts the Jacobian outside the tolerance."""
    exact = gain_sensitivity
    monkeypatch.setattr(sensitivity, "gain_sensitivity",
                        lambda *a, **k: exact(*a, **k) * (1 + 1e-4))
    x = _points((0,))[1][1]
    s = x90_sensitivity(plant, "adm", _weights(x))
    fd = _central(lambda y: _x90(plant, "adm", y), x)
    assert _excess(s.jacobian, fd, s.x90).max() > 5.0


def _problem_with_cross_term(plant: Plant, N_scale: float) -> tuple[LqrProblem,
                                                                     NDArray[np.float64]]:
    """An LQR problem on the half-car with a cross term ``N`` (the seats as if actuated:
    ``N = Cz' S Dz`` with an invented ``Dz``), its ``Q - N R^-1 N'`` positive definite."""
    car = plant.car
    rng = np.random.default_rng(7)
    Cz = car.passenger_acceleration_rows
    Dz = N_scale * rng.normal(size=(2, 2)) * 1e-3
    S = np.diag([25.0, 12.5])
    R = np.diag([1e-6, 2e-6]) + Dz.T @ S @ Dz
    Q = np.diag([30.0, 20.0, 10.0, 5.0, 40.0, 40.0, *[1e-3] * 6]) + Cz.T @ S @ Cz
    N = Cz.T @ S @ Dz
    return LqrProblem(car.A, car.B, 0.5 * (Q + Q.T), R, N), Dz


def test_gain_derivative_with_a_cross_term_equals_central_differences(plant: Plant) -> None:
    """``dK = R^-1 (B' dP + dN' - dR K)`` with ``Acl' dP + dP Acl + dQ - dN K - K' dN' + K' dR
    K = 0``, the cross term included (zero on the paper's car), against scipy's Riccati
    solution at ``+- h`` along random directions of ``(Q, R, N)``."""
    prob, _ = _problem_with_cross_term(plant, 1.0)
    assert np.abs(prob.N).max() > 0
    rng = np.random.default_rng(8)
    n, m = prob.B.shape
    d = 4
    G = rng.normal(size=(d, n, n))
    dQ = 0.1 * (G @ G.transpose(0, 2, 1)) * np.abs(np.diag(prob.Q))[None, :, None]
    dQ = 0.5 * (dQ + dQ.transpose(0, 2, 1))
    dR = np.stack([np.diag(rng.uniform(0.1, 1.0, m)) * np.diag(prob.R) for _ in range(d)])
    dN = 0.1 * rng.normal(size=(d, n, m)) * np.abs(prob.N).max()

    def gain(t: float, i: int) -> NDArray[np.float64]:
        R = prob.R + t * dR[i]
        P = sla.solve_continuous_are(prob.A, prob.B, prob.Q + t * dQ[i], R,
                                     s=prob.N + t * dN[i])
        return np.linalg.solve(R, prob.B.T @ P + (prob.N + t * dN[i]).T)

    K = gain(0.0, 0)
    eig = np.linalg.eig(prob.A - prob.B @ K)
    dK = gain_sensitivity(prob, K, eig, dQ, dR, dN)
    for i in range(d):
        h = 1e-6
        fd = (gain(h, i) - gain(-h, i)) / (2 * h)
        assert np.abs(dK[i] - fd).max() <= 1e-5 * np.abs(fd).max(), i
    # and the test sees a wrong sign of the cross term's contribution
    wrong = gain_sensitivity(prob, K, eig, dQ, dR, -dN)
    fd = (gain(1e-6, 0) - gain(-1e-6, 0)) / 2e-6
    assert np.abs(wrong[0] - fd).max() > 1e-3 * np.abs(fd).max()


def _screened(constraints: dict[str, float]) -> set[str]:
    """The robustness constraints whose Jacobian rows are screened to zero: all of them
    when every one is at least SCREEN inside its limit."""
    robust = [k for k in constraints if is_robust_constraint(k)]
    if robust and max(constraints[k] for k in robust) <= -SCREEN:
        return set(robust)
    return set()


def test_robustness_rows_near_their_limits_equal_central_differences() -> None:
    """With a disk-margin limit near the design's own margin the rows are not screened: the
    forward differences in the gain equal central differences of measure."""
    import dataclasses

    from halfcar_tune.model.robustness import Robustness

    base = prepare("paper")
    x = np.random.default_rng(11).uniform(-3, 3, 10)
    alpha = robust_measures_alpha(base, x)
    s0 = dataclasses.replace(base.scenario, robustness=Robustness(
        min_disk_margin=0.95 * alpha, max_time_constant=4.0))
    plant = prepare(s0)
    s = measure_sensitivity(plant, "adm", _weights(x))
    assert not _screened(s.constraints)
    m = measure(plant, "adm", _weights(x))
    J = np.vstack([*(s.parts_jacobian[k] for k in OBJECTIVES), s.constraints_jacobian])
    names = [*(f"{k}{i}" for k in OBJECTIVES for i in range(len(s.parts[k]))),
             *s.constraints]
    fd = _central(lambda y: _terms(measure(plant, "adm", _weights(y))), x)
    row = names.index("disk_margin")
    assert np.abs(J[row]).max() > 0
    np.testing.assert_allclose(J[row], fd[row], rtol=0.05,
                               atol=0.05 * np.abs(fd[row]).max())
    assert _terms(s) == pytest.approx(_terms(m), rel=1e-10, abs=1e-12)


def robust_measures_alpha(plant: Plant, x: NDArray[np.float64]) -> float:
    from halfcar_tune.compute.evaluate import make_design
    from halfcar_tune.study.problem.robustness_terms import state_robust_measures

    return state_robust_measures(plant, make_design(plant, "adm", _weights(x)).K
                                 ).disk_margin.alpha


def _terms(m: object) -> NDArray[np.float64]:
    parts = m.parts  # type: ignore[attr-defined]
    return np.array([*(t for k in OBJECTIVES for t in parts[k]),
                     *m.constraints.values()])  # type: ignore[attr-defined]


@pytest.mark.parametrize("scenario", ["paper", "paper-robust"])
@pytest.mark.parametrize("comfort", ["raw", "wk"])
@pytest.mark.parametrize("method", ["adm", "cm"])
def test_measure_sensitivity_equals_central_differences_of_measure(
        scenario: str, comfort: str, method: str) -> None:
    """Every part and constraint of :func:`measure`, in its order and names, every comfort
    measure, nominal and robust."""
    plant = prepare(scenario)
    x = np.random.default_rng(11).uniform(-3, 3, 10)
    s = measure_sensitivity(plant, method, _weights(x), comfort=comfort)
    m = measure(plant, method, _weights(x), comfort=comfort)
    assert list(s.constraints) == list(m.constraints)
    assert {k: len(v) for k, v in s.parts.items()} == {k: len(v) for k, v in m.parts.items()}
    J = np.vstack([*(s.parts_jacobian[k] for k in OBJECTIVES), s.constraints_jacobian])
    assert _terms(s) == pytest.approx(_terms(m), rel=1e-10, abs=1e-12)
    fd = _central(lambda y: _terms(measure(plant, method, _weights(y), comfort=comfort)), x)
    magnitude = np.array([*(t for k in OBJECTIVES for t in s.parts[k]),
                          *(c + 1.0 for c in s.constraints.values())])  # x90 / scale
    # the robustness constraints a quarter or more inside their limits have zero rows
    # (robustness_terms.SCREEN: SLSQP sees their exact values); the others are compared
    names = [*(f"{k}{i}" for k in OBJECTIVES for i in range(len(s.parts[k]))),
             *s.constraints]
    # (forward differences in the gain, exact to first order: compared to 2 %)
    screened = _screened(s.constraints)
    robust = [n for n in s.constraints if is_robust_constraint(n)]
    for k in robust:
        row = J[names.index(k)]
        if k in screened:
            assert s.constraints[k] <= -SCREEN
            assert not row.any()
        else:
            ref = fd[names.index(k)]
            np.testing.assert_allclose(row, ref, rtol=0.02, atol=0.02 * np.abs(ref).max())
    keep = [i for i, n in enumerate(names) if n not in robust]
    err = _excess(J[keep], fd[keep], magnitude[keep])
    assert err.max() <= 1.0, err.max()
