"""LQR designs of the paper: CM (Eq. 6 to 8) and ADM (Eq. 11 to 19), via Bryson's rule.

Weights become matrices by Bryson's rule (docs/paper-notes.md §10): ``Q_ii = w_i / limit_i^2``
on the six displacement states, ``R = diag(w_f / f_limit^2)`` and
``S = diag(w_acc / acc_limit^2)``. ADM is implemented in the general output-weighted form of
MATLAB's ``lqry``: for a weighted output ``z = Cz x + Dz u`` the cost ``z' S z`` adds
``Cz' S Cz`` to Q, ``Cz' S Dz`` as the cross term N and ``Dz' S Dz`` to R. For the passenger
accelerations ``Dz = 0`` and the result is Eq. (19), ``Qn = Q + v1' S1 v1 + v2' S2 v2``, with
``v1``, ``v2`` the model's acceleration rows, not the printed Eq. (16) (§3).

The Riccati equation (docs/paper-notes.md §2:
``A'P + PA - (PB + N) R^-1 (B'P + N') + Q = 0``) is solved by the ordered real Schur form of
the Hamiltonian on diagonally scaled states, which is several times faster than
:func:`scipy.linalg.solve_continuous_are` and agrees with it to better than 1e-9 relative on
the test designs; the solution is accepted only when its residual is small and the closed loop
is stable, and otherwise the scipy solver is used.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray
from scipy.linalg import lapack

from halfcar_tune.errors import DesignError
from halfcar_tune.model.scenario import Limits, VelocityWeights, Weights
from halfcar_tune.model.vehicle import COORDINATES, HalfCar

__all__ = ["METHODS", "Design", "LqrProblem", "bryson", "design", "lqr", "lqr_problem"]

Method = Literal["passive", "cm", "adm"]
METHODS: tuple[str, ...] = ("passive", "cm", "adm")


@dataclass(frozen=True)
class LqrProblem:
    """``min integral x'Qx + 2x'Nu + u'Ru dt`` subject to ``x' = Ax + Bu``."""

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    Q: NDArray[np.float64]
    R: NDArray[np.float64]
    N: NDArray[np.float64]


@dataclass(frozen=True)
class Design:
    """A state-feedback design ``u = -K x``."""

    method: str
    """``passive``, ``cm`` or ``adm``."""
    K: NDArray[np.float64]
    """Gain [N per state unit], 2x12 (zero for passive)."""
    P: NDArray[np.float64] | None
    """Riccati solution (None for passive)."""
    problem: LqrProblem | None
    """The weighted problem solved (None for passive)."""
    eigvals: NDArray[np.complex128]
    """Eigenvalues of the closed-loop plant ``A - B K`` [1/s]."""
    eigvecs: NDArray[np.complex128]
    """Right eigenvectors of ``A - B K``, one per column."""

    @property
    def spectral_abscissa(self) -> float:
        """Largest real part of the closed-loop eigenvalues [1/s]."""
        return float(np.max(self.eigvals.real))


def bryson(
    weights: Weights, limits: Limits, velocity_weights: VelocityWeights | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Q, R and S from dimensionless weights by Bryson's rule.

    .. math:: Q_{ii} = w_i / \\bar{x}_i^2, \\quad R_{jj} = w_{f_j} / \\bar{f}_j^2,
              \\quad S_{kk} = w_{a_k} / \\bar{a}_k^2

    Returns
    -------
    Q : ndarray (12, 12)
        State weight [1/state unit^2]; rate states take ``velocity_weights``.
    R : ndarray (2, 2)
        Force weight [1/N^2].
    S : ndarray (2, 2)
        Passenger-acceleration weight [s^4/m^2].
    """
    def ratio(name: str) -> float:
        return float(getattr(weights, name) / getattr(limits, name) ** 2)

    q = [ratio(c) for c in COORDINATES]
    q += list(velocity_weights.as_tuple()) if velocity_weights else [0.0] * 6
    Q = np.diag(q)
    R = np.diag([ratio("f1"), ratio("f2")])
    S = np.diag([ratio("xp1_acc"), ratio("xp2_acc")])
    return Q, R, S


def lqr_problem(
    car: HalfCar, Q: NDArray[np.float64], R: NDArray[np.float64], S: NDArray[np.float64] | None
) -> LqrProblem:
    """The CM problem (``S`` None) or the ADM problem with ``z = [xp1'', xp2''] = Cz x + Dz u``."""
    n, m = car.B.shape
    if S is None:
        return LqrProblem(car.A, car.B, Q, R, np.zeros((n, m)))
    Cz = car.passenger_acceleration_rows
    Dz = car.B[[car.index("xp1_dot"), car.index("xp2_dot")], :]  # zero: seats carry no actuator
    Qn = Q + Cz.T @ S @ Cz
    Rn = R + Dz.T @ S @ Dz
    return LqrProblem(car.A, car.B, 0.5 * (Qn + Qn.T), 0.5 * (Rn + Rn.T), Cz.T @ S @ Dz)


@lru_cache(maxsize=32)
def _stabilisable(A_bytes: bytes, B_bytes: bytes, n: int, m: int) -> bool:
    A = np.frombuffer(A_bytes).reshape(n, n)
    B = np.frombuffer(B_bytes).reshape(n, m)
    for lam in np.linalg.eigvals(A):
        if lam.real >= -1e-12:
            M = np.hstack([A - lam * np.eye(n), B.astype(complex)])
            if np.linalg.matrix_rank(M) < n:
                return False
    return True


def _check(prob: LqrProblem) -> NDArray[np.float64]:
    """Check the problem's assumptions (R > 0, Q - N R^-1 N' >= 0, stabilisable); return R^-1."""
    R, Q, N = prob.R, prob.Q, prob.N
    if not np.isfinite(Q.sum() + R.sum() + N.sum()):
        raise DesignError("weights are not finite")
    d = np.diag(R)
    diagonal = np.count_nonzero(R) == np.count_nonzero(d)
    r_min = d.min() if diagonal else np.linalg.eigvalsh(R)[0]
    if r_min <= 1e-14 * max(1.0, float(np.abs(R).max())):
        raise DesignError(
            f"R must be positive definite (smallest eigenvalue {r_min:.3g}): "
            "give both force weights f1 and f2 a positive value"
        )
    Rinv = np.diag(1.0 / d) if diagonal else np.linalg.inv(R)
    Qs = Q - N @ Rinv @ N.T if N.any() else Q
    # positive semidefinite to a relative tolerance: Cholesky of a slightly shifted matrix
    shift = 1e-10 * max(1.0, float(np.abs(np.diag(Qs)).max()))
    try:
        np.linalg.cholesky(0.5 * (Qs + Qs.T) + shift * np.eye(Qs.shape[0]))
    except np.linalg.LinAlgError:
        q_min = np.linalg.eigvalsh(0.5 * (Qs + Qs.T))[0]
        raise DesignError(
            f"Q - N R^-1 N' must be positive semidefinite (min eig {q_min:.3g})"
        ) from None
    n, m = prob.B.shape
    if not _stabilisable(prob.A.tobytes(), prob.B.tobytes(), n, m):
        raise DesignError("the plant is not stabilisable by the actuator forces")
    return np.asarray(Rinv, dtype=float)


_SCALES: dict[bytes, NDArray[np.float64]] = {}


def _scales(prob: LqrProblem) -> NDArray[np.float64]:
    """Diagonal state scaling: the balancing of A, so that all states weigh alike (cached)."""
    key = prob.A.tobytes()
    scale = _SCALES.get(key)
    if scale is None:
        _, (scale, _) = sla.matrix_balance(prob.A, permute=False, separate=True)
        if len(_SCALES) > 64:
            _SCALES.clear()
        _SCALES[key] = scale
    return scale


def _stable(re: float, im: float) -> bool:
    return re < 0.0


def _schur_care(prob: LqrProblem, Rinv: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Riccati solution from the ordered Schur form of the scaled Hamiltonian, or None."""
    A, B, Q, N = prob.A, prob.B, prob.Q, prob.N
    n = A.shape[0]
    t = _scales(prob)
    # x = T xs with T = diag(t): well-scaled states (the input scaling cancels in B R^-1 B').
    As = A * (1 / t)[:, None] * t[None, :]
    Bs = B * (1 / t)[:, None]
    Qs = Q * t[:, None] * t[None, :]
    if N.any():
        Ns = N * t[:, None]
        Rinv_NT = Rinv @ Ns.T
        Ah = As - Bs @ Rinv_NT
        Qh = Qs - Ns @ Rinv_NT
    else:
        Ah, Qh = As, Qs
    BRB = Bs @ Rinv @ Bs.T
    H = np.empty((2 * n, 2 * n))
    H[:n, :n] = Ah
    H[:n, n:] = -BRB
    H[n:, :n] = -Qh
    H[n:, n:] = -Ah.T
    if not np.isfinite(H.sum()):
        return None
    # Real Schur form with the stable eigenvalues first (LAPACK dgees with a selector).
    _, sdim, _, _, U, _, info = lapack.dgees(_stable, H, sort_t=1)
    if info != 0 or sdim != n:
        return None
    U11, U21 = U[:n, :n], U[n:, :n]
    try:
        Ps = np.linalg.solve(U11.T, U21.T).T
    except np.linalg.LinAlgError:
        return None
    Ps = 0.5 * (Ps + Ps.T)
    P = Ps / t[:, None] / t[None, :]
    return P


def _residual(prob: LqrProblem, P: NDArray[np.float64], Rinv: NDArray[np.float64]) -> float:
    A, B, Q, N = prob.A, prob.B, prob.Q, prob.N
    PBN = P @ B + N
    AP = A.T @ P
    res = AP + AP.T - PBN @ Rinv @ PBN.T + Q
    scale = max(float(np.linalg.norm(Q)), float(np.linalg.norm(AP)), 1e-300)
    return float(np.linalg.norm(res)) / scale


def lqr(
    prob: LqrProblem, *, fast: bool = True
) -> tuple[
    NDArray[np.float64], NDArray[np.float64], NDArray[np.complex128], NDArray[np.complex128]
]:
    """Solve the LQR problem.

    Parameters
    ----------
    prob : LqrProblem
        The weighted problem.
    fast : bool
        Try the scaled Hamiltonian Schur solver first (default); otherwise, or when it fails
        its checks, use :func:`scipy.linalg.solve_continuous_are`.

    Returns
    -------
    K : ndarray (m, n)
        ``K = R^-1 (B' P + N')``, Eq. (7) with the cross term.
    P : ndarray (n, n)
        Stabilising solution of the Riccati equation.
    eigvals, eigvecs : ndarray
        Eigen-decomposition of the closed loop ``A - B K``.

    Raises
    ------
    DesignError
        R not positive definite, Q not positive semidefinite, an unstabilisable plant, or no
        stabilising solution.
    """
    Rinv = _check(prob)
    P = _schur_care(prob, Rinv) if fast else None
    if P is None or not np.isfinite(P.sum()) or _residual(prob, P, Rinv) > 1e-9:
        try:
            P = sla.solve_continuous_are(prob.A, prob.B, prob.Q, prob.R, s=prob.N)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"the Riccati equation has no stabilising solution: {exc}") from None
    K = Rinv @ (prob.B.T @ P + prob.N.T)
    if not np.isfinite(K.sum()):
        raise DesignError("the Riccati solution is not finite")
    eig, vec = np.linalg.eig(prob.A - prob.B @ K)
    if np.max(eig.real) >= 0:
        raise DesignError(
            f"the design does not stabilise the plant (spectral abscissa {np.max(eig.real):.3g})"
        )
    return K, P, eig, vec


def design(
    car: HalfCar,
    *,
    method: str,
    weights: Weights,
    limits: Limits,
    velocity_weights: VelocityWeights | None = None,
    fast: bool = True,
) -> Design:
    """A passive, CM or ADM design for the half-car.

    Parameters
    ----------
    car : HalfCar
        The plant.
    method : {"passive", "cm", "adm"}
        ``cm``: Eq. (6), states and forces weighted; ``adm``: Eq. (11), passenger
        accelerations weighted too.
    weights, limits, velocity_weights
        Bryson's rule inputs, see :func:`bryson`.
    fast : bool
        Use the fast Riccati solver (see :func:`lqr`).
    """
    if method not in METHODS:
        raise DesignError(f"unknown method {method!r} (known: {', '.join(METHODS)})")
    if method == "passive":
        eig, vec = np.linalg.eig(car.A)
        return Design("passive", np.zeros(car.B.T.shape), None, None, eig, vec)
    Q, R, S = bryson(weights, limits, velocity_weights)
    prob = lqr_problem(car, Q, R, S if method == "adm" else None)
    K, P, eig, vec = lqr(prob, fast=fast)
    return Design(method, K, P, prob, eig, vec)
