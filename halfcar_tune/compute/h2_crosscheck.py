"""The H2 = LQR cross-check: the state-feedback H2 problem solved as a semidefinite programme
(cvxpy + Clarabel, the settings of :mod:`halfcar_tune.compute.lmi`) against the Riccati
design. Only the ``crosscheck`` command imports this module.

**Cross-check.** For ``x' = A x + B u + Bw w`` with performance output ``z = Cz x + Dz u``
(``[Cz Dz]' [Cz Dz] = [[Q, N], [N', R]]``, so ADM's acceleration weighting is folded in), the
state-feedback H2 problem is the SDP

.. math:: \\min \\operatorname{tr} W \\;\\text{s.t.}\\;
          A X + X A' + B Y + Y' B' + B_w B_w' \\preceq 0,\\;
          \\begin{bmatrix} W & C_z X + D_z Y \\\\ (C_z X + D_z Y)' & X \\end{bmatrix} \\succeq 0

with ``u = Y X^-1 x``. With full state feedback and ``Bw`` of full rank its optimum is the LQR
gain (whatever ``Bw``) and ``tr W = tr(Bw' P Bw)`` with ``P`` the Riccati solution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.design import Design
from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.compute.lmi import (
    lyap_balanced,
    solve_programme,
    state_scales,
    variable_values,
)
from halfcar_tune.compute.riccati import LqrProblem
from halfcar_tune.errors import SolverError

__all__ = ["CrossCheck", "h2_crosscheck"]


@dataclass(frozen=True)
class CrossCheck:
    """Agreement of the H2 SDP with the Riccati design."""

    status: str
    gain_rel_diff: float
    """``||K_sdp - K_lqr||_F / ||K_lqr||_F`` (original units)."""
    cost_rel_diff: float
    """``|tr W - tr(Bw' P Bw)| / tr(Bw' P Bw)``."""
    K_sdp: NDArray[np.float64]


def _psd_factor(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """``F`` with ``F' F = M`` for a positive semidefinite ``M`` (rank-revealing)."""
    lam, V = np.linalg.eigh(0.5 * (M + M.T))
    keep = lam > 1e-14 * max(lam.max(), 1e-300)
    return np.sqrt(lam[keep])[:, None] * V[:, keep].T


def _closed_loop_whitening(A: NDArray[np.float64]) -> NDArray[np.float64]:
    """``L`` with ``L L' = X``, the covariance of ``x' = A x + w`` under unit white noise.

    Eigenvalues of ``X`` below ``1e-14`` of the largest are raised to it, so that ``L`` is
    invertible.
    """
    X = lyap_balanced(A, np.eye(A.shape[0]))
    lam, V = np.linalg.eigh(0.5 * (X + X.T))
    if lam[-1] <= 0:
        raise SolverError("the design's closed-loop covariance is not positive definite")
    return V * np.sqrt(np.maximum(lam, lam[-1] * 1e-14))[None, :]


def h2_crosscheck(plant: Plant, design: Design) -> CrossCheck:
    """Solve the H2 state-feedback SDP for a design's weights and compare with its Riccati K.

    The states are scaled by their passive standard deviation and the forces by their limits;
    ``Bw`` is the identity in these scaled coordinates, so the LQR cost is
    ``tr P_s``. The SDP is then posed in the coordinates ``x_s = L x_w`` that whiten the
    design's own closed-loop covariance (``L L' = X_K``, the solution of
    ``(A_s - B_s K_s) X_K + X_K (A_s - B_s K_s)' + I = 0``), with the weight matrix divided by
    ``tr P_s / n`` so that the optimal ``tr W`` is ``n``.

    Passive scaling alone leaves the programme badly scaled for some designs of the search:
    for trial 185 of the default study the optimal ``X`` has eigenvalues from 3.3e-3 to 333
    (condition number 1.0e5) while ``tr W`` is 314, and Clarabel stops with a numerical error
    (of 71 designs of that study, 4 failed so; whether one does changes with the last bit of
    the data). In the whitened coordinates the optimal ``X`` is ``I`` and every one of them
    solves, the gains agreeing to 4.4e-5 and the costs to 8.8e-9. The optimum of the SDP does
    not depend on the coordinates, so this choice cannot make a wrong gain agree: a gain that
    is not the H2 optimum still differs from the SDP's by its own error.

    Raises
    ------
    SolverError
        The design is passive, the solver fails, or it returns no solution.
    """
    prob: LqrProblem | None = design.problem
    if prob is None or design.P is None:
        raise SolverError("the passive design has no weights to cross-check")
    n, m = prob.B.shape
    t = state_scales(plant)[:n]  # plant states come first in the augmented state
    f = np.array([plant.scenario.limits.f1, plant.scenario.limits.f2])
    # x = T xs, u = F us
    As = prob.A * (1 / t)[:, None] * t[None, :]
    Bs = prob.B * (1 / t)[:, None] * f[None, :]
    Qs = prob.Q * t[:, None] * t[None, :]
    Ns = prob.N * t[:, None] * f[None, :]
    Rs = prob.R * f[:, None] * f[None, :]
    Ps = design.P * t[:, None] * t[None, :]
    cost_lqr = float(np.trace(Ps))
    # xs = L xw: the design's closed-loop covariance is I in xw
    L = _closed_loop_whitening(As - Bs @ (design.K * t[None, :] / f[:, None]))
    Li = np.linalg.inv(L)
    Aw, Bw, Ew = Li @ As @ L, Li @ Bs, Li
    scale = cost_lqr / n
    F = _psd_factor(np.block([[L.T @ Qs @ L, L.T @ Ns], [Ns.T @ L, Rs]]) / scale)
    Cz, Dz = F[:, :n], F[:, n:]
    p = F.shape[0]
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((m, n))
    Wv = cp.Variable((p, p), symmetric=True)
    lyap = Aw @ X + X @ Aw.T + Bw @ Y + Y.T @ Bw.T + Ew @ Ew.T
    CX = Cz @ X + Dz @ Y
    cons = [lyap << 0, cp.bmat([[Wv, CX], [CX.T, X]]) >> 0]
    problem = cp.Problem(cp.Minimize(cp.trace(Wv)), cons)
    status = solve_programme(problem)
    if status != cp.OPTIMAL:
        return CrossCheck(status, math.nan, math.nan, np.full((m, n), np.nan))
    Ks = variable_values(Y) @ np.linalg.inv(variable_values(X)) @ Li  # u_s = Kw xw = Kw L^-1 xs
    K_sdp = -(f[:, None] * Ks / t[None, :])  # our convention u = -K x
    return CrossCheck(
        status=status,
        gain_rel_diff=float(np.linalg.norm(K_sdp - design.K) / np.linalg.norm(design.K)),
        cost_rel_diff=abs(float(problem.value) * scale - cost_lqr) / cost_lqr,
        K_sdp=K_sdp,
    )
