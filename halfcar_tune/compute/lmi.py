"""Semidefinite programmes (cvxpy + Clarabel): the comfort bound, and the solver settings the
H2 = LQR cross-check (:mod:`halfcar_tune.compute.h2_crosscheck`) shares.

Only the ``crosscheck`` and ``bound`` commands import this module.

**Bound.** On the augmented state ``z = [x, road, delay]`` (the plant, the road shaping filter
and the Pade states of the rear-wheel delay, as the evaluation uses them), the covariance of
``z' = (Aa + Ba K) z + Ea xi`` under any stabilising ``K`` is the least ``X`` with
``Aa X + X Aa' + Ba Y + Y' Ba' + W Ea Ea' <= 0``, ``Y = K X``, and the variance of an output
``c z + d u`` is at most ``g`` iff ``[[g, c X + d Y], [., X]] >= 0``. Minimising the larger
passenger-acceleration variance subject to every other Table 3 limit and both force limits is
therefore an exact convex programme over all linear static feedback of the augmented state. It
may feed back the road and delay states, which the paper's controller cannot see, so its
optimum bounds from below the comfort of every design the search can produce.

States are scaled by their passive standard deviation and forces by their limit before the
solve (unscaled, the solvers stop at ``optimal_inaccurate``); a result is used only when the
solver reports ``optimal``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import LAMBDA90, Plant
from halfcar_tune.compute.lmi_result import BOUND_TOLERANCE, BoundResult
from halfcar_tune.errors import SolverError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Limits

__all__ = ["BOUND_OUTPUTS", "BOUND_TOLERANCE", "CAP_OUTPUTS", "BoundResult", "bound_caps",
           "comfort_bound", "lyap_balanced", "solve_programme", "state_scales",
           "variable_values"]

SOLVER_OPTIONS = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-8, "tol_feas": 1e-9,
                  "tol_ktratio": 1e-7, "max_iter": 400, "max_threads": 1}
"""Clarabel settings. One thread: with two, its factorisations differ from run to run in the
last digits, and so did the status of these degenerate programmes."""
RETRY_OPTIONS = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-6, "tol_feas": 1e-7, "max_iter": 400,
                 "max_threads": 1}


def solve_programme(problem: cp.Problem, options: dict[str, Any] | None = None) -> str:
    """Solve with Clarabel at ``options`` (:data:`SOLVER_OPTIONS`); the status."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "solution may be inaccurate"
            problem.solve(solver=cp.CLARABEL, **(options or SOLVER_OPTIONS))
    except cp.error.SolverError as exc:
        raise SolverError(f"the SDP solver failed: {' '.join(str(exc).split())}") from None
    return str(problem.status)


def variable_values(v: cp.Variable) -> NDArray[np.float64]:
    if v.value is None:
        raise SolverError("the SDP returned no solution")
    return np.asarray(v.value, dtype=float)


@dataclass(frozen=True)
class BoundModel:
    """The augmented plant the bound is computed on: plant states, then a balanced
    truncation of the road-and-delay block (its covariance is rank-deficient to 1e-11: the
    Pade states are nearly deterministic functions of the road, which no SDP solver can
    handle), with the outputs of Table 3."""

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    E: NDArray[np.float64]
    W: float
    C: NDArray[np.float64]
    """Rows of :data:`BOUND_OUTPUTS` over the states (force rows zero)."""
    D: NDArray[np.float64]
    """Rows of :data:`BOUND_OUTPUTS` over the forces."""
    n_inputs: int
    """States kept of the road-and-delay block."""
    to_inputs: NDArray[np.float64]
    """``T``: the augmented road-and-delay states are ``T`` times the bound model's."""
    from_inputs: NDArray[np.float64]
    """The inverse map, from the augmented road-and-delay states to the bound model's."""

    def augmented_gain(self, K: NDArray[np.float64]) -> NDArray[np.float64]:
        """A gain over the bound model's state as a gain over ``[plant, road, delay]``."""
        n = K.shape[1] - self.n_inputs
        return np.hstack([K[:, :n], K[:, n:] @ self.from_inputs])


def _sqrtm_psd(M: NDArray[np.float64]) -> NDArray[np.float64]:
    lam, V = np.linalg.eigh(0.5 * (M + M.T))
    return V * np.sqrt(np.maximum(lam, 0.0))[None, :]


def lyap_balanced(A: NDArray[np.float64], Q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Solve ``A X + X A' + Q = 0`` after diagonal balancing of A."""
    _, (tb, _) = sla.matrix_balance(A, permute=False, separate=True)
    As = A / tb[:, None] * tb[None, :]
    Xs = sla.solve_continuous_lyapunov(As, -Q / tb[:, None] / tb[None, :])
    return Xs * tb[:, None] * tb[None, :]


def bound_model(plant: Plant, *, hsv_tol: float = 0.0) -> BoundModel:
    """Plant plus the road-and-delay block in square-root balanced coordinates.

    The block, as a system from the road noise to everything it drives (the plant through
    ``A[plant, inputs]`` and the tyre-deflection outputs), is balanced; its Hankel singular
    values fall only from 1.7 to 0.006 (the delay is all-pass), so by default nothing is
    truncated (``hsv_tol = 0``), but its state covariance improves from a condition number
    of 1e11 to 300. The tests check that x90 on this model equals the evaluation's to 1e-6.
    """
    aug = plant.aug
    b = aug.blocks
    ip, ii = b["plant"], b["inputs"]
    rows = [VARIABLES.index(v) for v in BOUND_OUTPUTS]
    Ai = aug.A[ii, ii]
    Ei = aug.E[ii]
    Gi = aug.A[ip, ii]
    Ci_out = aug.C[:, ii][rows]
    Ci = np.vstack([Gi, aug.C[:, ii]])  # every output row, the Table 3 ones included
    Wc = lyap_balanced(Ai, aug.W * np.outer(Ei, Ei))
    Wo = lyap_balanced(Ai.T, Ci.T @ Ci)
    Lc, Lo = _sqrtm_psd(Wc), _sqrtm_psd(Wo)
    U, hsv, Vt = np.linalg.svd(Lo.T @ Lc)
    r = int(np.sum(hsv > hsv_tol * hsv[0]))
    S = 1.0 / np.sqrt(hsv[:r])
    T = Lc @ Vt[:r].T * S[None, :]
    Tinv = (S[:, None] * U[:, :r].T) @ Lo.T
    n = aug.n_plant
    A = np.zeros((n + r, n + r))
    A[:n, :n] = aug.A[ip, ip]
    A[:n, n:] = Gi @ T
    A[n:, n:] = Tinv @ Ai @ T
    B = np.vstack([aug.B[ip], np.zeros((r, 2))])
    E = np.concatenate([aug.E[ip], Tinv @ Ei])
    C = np.hstack([aug.C[:, ip][rows], Ci_out @ T])
    D = np.zeros((len(rows), 2))
    r1, r2 = aug.force_rows
    C[rows.index(r1)] = 0.0
    C[rows.index(r2)] = 0.0
    D[rows.index(r1), 0] = 1.0
    D[rows.index(r2), 1] = 1.0
    return BoundModel(A=A, B=B, E=E, W=aug.W, C=C, D=D, n_inputs=r, to_inputs=T,
                      from_inputs=Tinv)


def bound_model_x90(model: BoundModel, K: NDArray[np.float64]) -> NDArray[np.float64]:
    """x90 of :data:`BOUND_OUTPUTS` under ``u = K z`` on the bound model (Lyapunov)."""
    Acl = model.A + model.B @ K
    if np.max(np.linalg.eigvals(Acl).real) >= 0:
        raise SolverError("the gain does not stabilise the bound model")
    X = lyap_balanced(Acl, model.W * np.outer(model.E, model.E))
    Cf = model.C + model.D @ K
    return LAMBDA90 * np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", Cf, X, Cf), 0.0))


def state_scales(plant: Plant) -> NDArray[np.float64]:
    """Passive standard deviation of each plant state (the scaling of the cross-check)."""
    aug = plant.aug
    X = lyap_balanced(aug.A, aug.W * np.outer(aug.E, aug.E))
    sd = np.sqrt(np.maximum(np.diag(X), 0.0))
    return np.where(sd > 0, sd, 1.0)


_ACCELERATIONS = ("xp1_acc", "xp2_acc")
"""The comfort variables: the objective of the comfort programme."""
CAP_OUTPUTS: tuple[str, ...] = ("travel1", "travel2", "tyre1", "tyre2")
"""Responses beyond Table 3 that an x90 cap may hold in the bound (the buildability limits'
travel and tyre caps)."""
BOUND_OUTPUTS: tuple[str, ...] = (*TABLE3_VARIABLES, *CAP_OUTPUTS)
"""The outputs of the bound model, in its rows' order."""


def bound_caps(limits: Limits, caps: Mapping[str, float] | None = None) -> dict[str, float]:
    """The x90 cap [SI units] of every capped output: each Table 3 limit, then ``caps``
    (the smaller where both cap one output).

    Raises
    ------
    SolverError
        A cap on an output the bound model does not have, or not a positive number.
    """
    out = dict(limits.as_dict())
    for v, c in (caps or {}).items():
        if v not in BOUND_OUTPUTS:
            raise SolverError(f"no x90 cap on {v!r} in the bound (known: "
                              f"{', '.join(BOUND_OUTPUTS)})")
        if not (isinstance(c, int | float) and math.isfinite(c) and c > 0):
            raise SolverError(f"the x90 cap of {v} must be a positive number, got {c!r}")
        out[v] = min(out.get(v, math.inf), float(c))
    return out


@dataclass(frozen=True)
class _Lmi:
    """The covariance inequality of the bound model in scaled coordinates, and the one
    builder of its variance caps.

    States are scaled by ``t`` (their passive standard deviation, or 1) and forces by their
    limits; ``X`` bounds the scaled state covariance and ``Y = K X`` (scaled).
    """

    X: cp.Variable
    Y: cp.Variable
    constraints: tuple[cp.Constraint, ...]
    """``As X + X As' + Bs Y + Y' Bs' + W Es Es' <= 0`` and ``X >= margin I``."""
    rows: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]
    """Per capped variable (Table 3's and :func:`bound_caps`'), its output ``c z + d u`` over
    the scaled state and forces, divided by its cap ``limit / LAMBDA90`` (so that the limit
    reads "variance <= 1")."""
    scales: NDArray[np.float64]
    """``[t, f1_limit, f2_limit]``."""

    def variance_at_most(self, variable: str, bound: float | cp.Expression) -> cp.Constraint:
        """``variance(variable) / cap^2 <= bound``: ``c X c' <= bound``, linear in ``X``, for
        an output without a force term; the Schur block ``[[bound, c X + d Y], [., X]] >= 0``
        for the forces."""
        c, d = self.rows[variable]
        if not np.any(d):
            return c @ self.X @ c <= bound
        row = (c @ self.X + d @ self.Y)[None, :]
        corner = (np.array([[bound]]) if isinstance(bound, float)
                  else cp.reshape(bound, (1, 1), order="C"))
        return cp.bmat([[corner, row], [row.T, self.X]]) >> 0


def _lmi(model: BoundModel, limits: Limits, *, margin: float = 0.0, scale: bool = True,
         caps: Mapping[str, float] | None = None) -> _Lmi:
    """The bound model's covariance inequality with ``X >= margin I``, states scaled by their
    passive standard deviation (``scale``) or not; the variance caps of the Table 3 limits
    and of ``caps`` (:func:`bound_caps`)."""
    n = model.A.shape[0]
    if scale:  # each state by its passive standard deviation
        X0 = lyap_balanced(model.A, model.W * np.outer(model.E, model.E))
        t = np.sqrt(np.maximum(np.diag(X0), 1e-300))
    else:
        t = np.ones(n)
    f = np.array([limits.f1, limits.f2])
    As = model.A * (1 / t)[:, None] * t[None, :]
    Bs = model.B * (1 / t)[:, None] * f[None, :]
    Es = model.E / t
    lim = bound_caps(limits, caps)
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((2, n))
    # Scaled states have unit passive variance, and each output is divided by its cap
    # (limit / lambda90), so every constraint reads "variance <= 1".
    constraints = (As @ X + X @ As.T + Bs @ Y + Y.T @ Bs.T + model.W * np.outer(Es, Es) << 0,
                   X >> margin * np.eye(n))
    rows = {v: (model.C[i] * t / (lim[v] / LAMBDA90), model.D[i] * f / (lim[v] / LAMBDA90))
            for i, v in enumerate(BOUND_OUTPUTS) if v in lim}
    return _Lmi(X, Y, constraints, rows, np.r_[t, f])


def _feasibility_programme(model: BoundModel, limits: Limits, *, drop: str | None = None,
                           caps: Mapping[str, float] | None = None
                           ) -> tuple[cp.Problem, _Lmi]:
    """Minimise the common relaxation ``s`` of the caps: every capped variance but the
    accelerations (and ``drop``) at most ``1 + s``. Always feasible; ``s <= 0`` when some
    linear feedback meets those limits."""
    lmi = _lmi(model, limits, caps=caps)
    s = cp.Variable()
    cons = list(lmi.constraints)
    cons += [lmi.variance_at_most(v, 1.0 + s) for v in lmi.rows
             if v not in _ACCELERATIONS and v != drop]
    return cp.Problem(cp.Minimize(s), cons), lmi


def _comfort_programme(model: BoundModel, limits: Limits, *, margin: float = 0.0,
                       scale: bool = True, tighten: float = 0.0,
                       caps: Mapping[str, float] | None = None) -> tuple[cp.Problem, _Lmi]:
    """Minimise ``g``, the larger scaled variance of the two accelerations, with every other
    capped variance at most ``1 - tighten``: ``g = (comfort)^2`` (equal acceleration
    limits)."""
    lmi = _lmi(model, limits, margin=margin, scale=scale, caps=caps)
    g = cp.Variable()
    cons = list(lmi.constraints)
    cons += [lmi.variance_at_most(v, g if v in _ACCELERATIONS else 1.0 - tighten)
             for v in lmi.rows]
    return cp.Problem(cp.Minimize(g), cons), lmi


def _least_value_programme(model: BoundModel, limits: Limits, variable: str,
                           caps: Mapping[str, float] | None = None
                           ) -> tuple[cp.Problem, _Lmi]:
    """Minimise the scaled variance ``g`` of ``variable`` with every other capped variance,
    the accelerations included, at most 1: ``cap sqrt(g)`` is the least x90 of
    ``variable`` that the other limits allow."""
    lmi = _lmi(model, limits, caps=caps)
    g = cp.Variable()
    cons = list(lmi.constraints)
    cons += [lmi.variance_at_most(v, g if v == variable else 1.0) for v in lmi.rows]
    return cp.Problem(cp.Minimize(g), cons), lmi


def _gain(lmi: _Lmi) -> NDArray[np.float64]:
    """The solved programme's gain ``K = Y X^-1``, ``u = K z`` in original units."""
    n = lmi.X.shape[0]
    t, f = lmi.scales[:n], lmi.scales[n:]
    Ks = variable_values(lmi.Y) @ np.linalg.inv(variable_values(lmi.X))
    return f[:, None] * Ks / t[None, :]


def _solve_optimal(problem: cp.Problem) -> str:
    """Solve; on ``optimal_inaccurate``, or on a solver failure, retry with the looser gap
    tolerance (1e-6 relative) that these programmes reach. (Clarabel 0.11 stops with a
    numerical error at the strict tolerances on the whitened comfort programme of
    ``paper-robust``'s condition ``v10-base-2x``, which the retry solves to optimal.)"""
    try:
        status = solve_programme(problem)
    except SolverError:
        status = cp.OPTIMAL_INACCURATE
    if status == cp.OPTIMAL_INACCURATE:
        status = solve_programme(problem, RETRY_OPTIONS)
    return status


FEASIBILITY_TOLERANCE = 1e-6
"""Relative excess of the variance caps below which the limits count as met."""


def _infeasible(plant: Plant, model: BoundModel, limits: Limits, slack: float,
                caps: Mapping[str, float] | None = None) -> BoundResult:
    """Which single limit, relaxed, makes the limits achievable, and to what value."""
    lim = bound_caps(limits, caps)
    relax: dict[str, float] = {}
    for v in lim:
        if v in ("xp1_acc", "xp2_acc"):
            continue
        p1, _ = _feasibility_programme(model, limits, drop=v, caps=caps)
        if _solve_optimal(p1) != cp.OPTIMAL or float(p1.value) > FEASIBILITY_TOLERANCE:
            continue
        p2, _ = _least_value_programme(model, limits, v, caps=caps)
        try:
            ok = _solve_optimal(p2) == cp.OPTIMAL
        except SolverError:
            ok = False
        # the least x90 of v with every other limit met (NaN if that solve did not converge)
        relax[v] = lim[v] * math.sqrt(max(float(p2.value), 0.0)) if ok else math.nan
    status = f"infeasible (every cap would need x{math.sqrt(1 + slack):.3g})"
    return BoundResult(scenario=plant.scenario.name, status=status, feasible=False,
                       comfort=math.nan, x90={}, achieved_comfort=math.nan, relax=relax)


PRECONDITION_MARGIN = 1e-8
"""``X >= PRECONDITION_MARGIN I`` in the first, preconditioning solve (see comfort_bound)."""


def _whitened(model: BoundModel, K: NDArray[np.float64]) -> tuple[BoundModel, NDArray[np.float64]]:
    """The model in coordinates where the closed-loop covariance under ``u = K z`` is I."""
    Xk = lyap_balanced(model.A + model.B @ K, model.W * np.outer(model.E, model.E))
    lam, V = np.linalg.eigh(0.5 * (Xk + Xk.T))
    L = V * np.sqrt(np.maximum(lam, lam[-1] * 1e-14))[None, :]
    Li = np.linalg.inv(L)
    return replace(model, A=Li @ model.A @ L, B=Li @ model.B, E=Li @ model.E, C=model.C @ L), L


RESCALED_TOLERANCE = 1e-3
"""Relative accuracy stated for a bound solved with the acceleration limits rescaled, when
it is looser than :data:`BOUND_TOLERANCE`."""


def comfort_bound(plant: Plant, caps: Mapping[str, float] | None = None) -> BoundResult:
    """The least comfort any linear static feedback of the augmented state can reach (see
    :func:`_comfort_bound`).

    The acceleration limits enter the programme only through its objective (the comfort is
    the acceleration x90 over them; the constraints are the other limits). When the solver
    fails at the scenario's own limits, the programme is solved again with both acceleration
    limits multiplied by ``k``, chosen so that they equal the passive car's larger
    acceleration x90 (then the optimum is of order one), and the comfort multiplied back by
    ``k``: the same optimum, better scaled. ``paper-literal`` (0.0196 m/s^2, a tenth of
    ``paper``'s limit, so a comfort of about 0.3 / 0.0196 x 0.196) needs it: Clarabel fails
    on its preconditioning programme at the literal limit.

    ``caps``: x90 caps [SI units] on responses beyond the Table 3 limits (any of
    :data:`BOUND_OUTPUTS`; on the forces the smaller of the cap and the Table 3 limit holds),
    every one convex in this programme: the scenario's x90 caps and saturation rule
    (:func:`~halfcar_tune.study.yardsticks.yardstick.scenario_caps`).

    Raises
    ------
    SolverError
        The solver fails at both scalings, or ends with a status other than optimal or
        infeasible.
    """
    limits = plant.scenario.limits
    try:
        return _comfort_bound(plant, limits, caps)
    except SolverError as first:
        model = bound_model(plant)
        X0 = lyap_balanced(model.A, model.W * np.outer(model.E, model.E))
        rows = [BOUND_OUTPUTS.index(v) for v in _ACCELERATIONS]
        passive = max(LAMBDA90 * math.sqrt(max(float(model.C[i] @ X0 @ model.C[i]), 0.0))
                      for i in rows)
        k = passive / limits.xp1_acc
        if not (math.isfinite(k) and k > 0) or abs(k - 1.0) < 1e-3:
            raise
        scaled = replace(limits, xp1_acc=limits.xp1_acc * k, xp2_acc=limits.xp2_acc * k)
        try:
            r = _comfort_bound(plant, scaled, caps)
        except SolverError as second:
            raise SolverError(f"{first} (and again with the acceleration limits rescaled "
                              f"by {k:.4g}: {second})") from None
    if not r.feasible:
        return r
    achieved = max(r.x90["xp1_acc"] / limits.xp1_acc, r.x90["xp2_acc"] / limits.xp2_acc)
    comfort = r.comfort * k
    # the rescaled solve ends at the retry's looser gap: on paper-literal the value came out
    # 6e-4 above its own gain's comfort; the stated tolerance says so (1e-3, never looser)
    gap = (comfort - achieved) / achieved
    if gap > RESCALED_TOLERANCE:
        raise SolverError(f"the bound SDP failed at the scenario's limits, and with the "
                          f"acceleration limits rescaled by {k:.4g} its value {comfort:.5g} "
                          f"exceeds its own gain's comfort {achieved:.5g}")
    return replace(r, comfort=comfort, achieved_comfort=achieved,
                   tolerance=RESCALED_TOLERANCE if gap > BOUND_TOLERANCE else BOUND_TOLERANCE,
                   status=f"{r.status} (solved with the acceleration limits rescaled by "
                          f"{k:.4g}, the same optimum)")


def _comfort_bound(plant: Plant, limits: Limits, caps: Mapping[str, float] | None = None
                   ) -> BoundResult:
    """The least comfort any linear static feedback of the augmented state can reach.

    The optimum is degenerate: the best feedback makes the seat deflections almost
    deterministic, so the optimal covariance is singular to 1e-16 and a direct solve stops at
    ``optimal_inaccurate`` (with any margin ``X >= eps I`` large enough to help, 1e-6, the
    value rises by 7 %). So the programme is solved twice: first with
    ``X >= PRECONDITION_MARGIN I`` in passive-scaled coordinates, only to obtain a
    near-optimal gain; then, without any margin, in the coordinates that whiten that gain's
    closed-loop covariance, where it is well conditioned. Only the second solve's result is
    used, and only if its status is ``optimal``; its gain is applied to the model and its x90
    recomputed with the Lyapunov equation and checked against the limits.

    Returns ``feasible=False`` when no linear state feedback meets the limits, with, for each
    single limit whose removal makes the programme feasible, the least value it would need.

    Raises
    ------
    SolverError
        The solver fails, or ends with a status other than optimal or infeasible.
    """
    lim = bound_caps(limits, caps)
    capped = [BOUND_OUTPUTS.index(v) for v in lim]
    cap_values = np.array([lim[v] for v in lim])
    model = bound_model(plant)
    # phase 1: the least common relaxation s of the caps (always feasible); s > 0: infeasible
    phase1, _ = _feasibility_programme(model, limits, caps=caps)
    if _solve_optimal(phase1) != cp.OPTIMAL:
        raise SolverError(f"the feasibility SDP ended with status {phase1.status!r}")
    if float(phase1.value) > FEASIBILITY_TOLERANCE:
        return _infeasible(plant, model, limits, float(phase1.value), caps)
    pre, pre_lmi = _comfort_programme(model, limits, margin=PRECONDITION_MARGIN, caps=caps)
    status0 = _solve_optimal(pre)
    if pre_lmi.X.value is None or pre_lmi.Y.value is None:
        raise SolverError(f"the preconditioning SDP ended with status {status0!r}")
    wmodel, L = _whitened(model, _gain(pre_lmi))
    for tighten in (0.0, 1e-6, 1e-4):
        problem, lmi = _comfort_programme(wmodel, limits, scale=False, tighten=tighten,
                                          caps=caps)
        status = _solve_optimal(problem)
        if status != cp.OPTIMAL:
            raise SolverError(f"the bound SDP ended with status {status!r}, not optimal")
        if tighten == 0.0:
            # g bounds (x90 / limit)^2 of both accelerations (equal limits): comfort = sqrt(g)
            comfort = math.sqrt(max(float(problem.value), 0.0))
        Kw = _gain(lmi)
        x90_all = bound_model_x90(wmodel, Kw)
        ratios = x90_all[capped] / cap_values
        others = np.array([r for v, r in zip(lim, ratios, strict=True)
                           if v not in _ACCELERATIONS])
        if others.max() <= 1.0 + 1e-9:
            break
    else:
        raise SolverError("the bound's gain does not meet the limits when recomputed")
    x90 = {v: float(x) for v, x in zip(BOUND_OUTPUTS, x90_all, strict=True)
           if v in TABLE3_VARIABLES or v in lim}
    achieved = max(x90["xp1_acc"] / limits.xp1_acc, x90["xp2_acc"] / limits.xp2_acc)
    K = Kw @ np.linalg.inv(L)  # back to the bound model's coordinates
    return BoundResult(scenario=plant.scenario.name, status=status, feasible=True,
                       comfort=comfort, x90=x90, achieved_comfort=achieved, relax={}, gain=K,
                       augmented_gain=model.augmented_gain(K))
