"""The continuous-time LQR problem and its Riccati solver.

``min integral x'Qx + 2x'Nu + u'Ru dt`` subject to ``x' = Ax + Bu``: the problem's assumptions
(:func:`check_problem`), the stabilising solution of ``A'P + PA - (PB + N) R^-1 (B'P + N') + Q
= 0`` from the ordered real Schur form of the scaled Hamiltonian (``dgees`` and ``dtrsen``),
checked by its residual, with :func:`scipy.linalg.solve_continuous_are` as the fallback
(:func:`lqr`), and the helpers the half-car's fast design (:mod:`halfcar_tune.compute.design`)
shares: the diagonal state scaling, the stabilisability test and an overflow-safe norm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray
from scipy.linalg import lapack

from halfcar_tune.errors import DesignError

__all__ = ["LqrProblem", "check_problem", "lqr", "safe_norm", "stabilisable", "state_scales"]


@dataclass(frozen=True)
class LqrProblem:
    """``min integral x'Qx + 2x'Nu + u'Ru dt`` subject to ``x' = Ax + Bu``."""

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    Q: NDArray[np.float64]
    R: NDArray[np.float64]
    N: NDArray[np.float64]


@lru_cache(maxsize=32)
def stabilisable(A_bytes: bytes, B_bytes: bytes, n: int, m: int) -> bool:
    A = np.frombuffer(A_bytes).reshape(n, n)
    B = np.frombuffer(B_bytes).reshape(n, m)
    for lam in np.linalg.eigvals(A):
        if lam.real >= -1e-12:
            M = np.hstack([A - lam * np.eye(n), B.astype(complex)])
            if np.linalg.matrix_rank(M) < n:
                return False
    return True


def check_problem(prob: LqrProblem) -> NDArray[np.float64]:
    """Check the problem's assumptions (R > 0, Q - N R^-1 N' >= 0, stabilisable); return R^-1."""
    R, Q, N = prob.R, prob.Q, prob.N
    if not np.isfinite(Q.sum() + R.sum() + N.sum()):
        raise DesignError("weights are not finite")
    d = np.diag(R)
    diagonal = np.count_nonzero(R) == np.count_nonzero(d)
    r_min = d.min() if diagonal else np.linalg.eigvalsh(R)[0]
    # relative to R's own scale: tiny but positive force weights (R = 4e-15 N^-2) are valid
    if not r_min > 1e-14 * float(np.abs(R).max()):
        raise DesignError(
            f"R must be positive definite (smallest eigenvalue {r_min:.3g}): "
            "give both force weights f1 and f2 a positive value"
        )
    Rinv = np.diag(1.0 / d) if diagonal else np.linalg.inv(R)
    Qs = Q - N @ Rinv @ N.T if N.any() else Q
    # positive semidefinite to a relative tolerance: Cholesky of a slightly shifted matrix
    # (relative to Q's scale: the Schur complement of a weighting matched to a gain,
    # compute/weighting.py, is zero up to the rounding of Q)
    shift = 1e-10 * max(1.0, float(np.abs(np.diag(Q)).max()), float(np.abs(np.diag(Qs)).max()))
    try:
        np.linalg.cholesky(0.5 * (Qs + Qs.T) + shift * np.eye(Qs.shape[0]))
    except np.linalg.LinAlgError:
        q_min = np.linalg.eigvalsh(0.5 * (Qs + Qs.T))[0]
        raise DesignError(
            f"Q - N R^-1 N' must be positive semidefinite (min eig {q_min:.3g})"
        ) from None
    n, m = prob.B.shape
    if not stabilisable(prob.A.tobytes(), prob.B.tobytes(), n, m):
        raise DesignError("the plant is not stabilisable by the actuator forces")
    return np.asarray(Rinv, dtype=float)


_SCALES: dict[bytes, NDArray[np.float64]] = {}


def state_scales(prob: LqrProblem) -> NDArray[np.float64]:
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


def _stable_schur(H: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Orthogonal Schur vectors of ``H`` with the ``n`` stable eigenvalues first, or None.

    ``dgees`` unsorted and then ``dtrsen`` with the stable eigenvalues selected: the same
    reordering that ``dgees`` does when it sorts, without a Python call per eigenvalue (those
    callbacks cost about as much as the decomposition).
    """
    n = H.shape[0] // 2
    T, _, wr, _, U, _, info = lapack.dgees(_stable, H, sort_t=0, overwrite_a=1)
    if info != 0:
        return None
    select = (wr < 0.0).astype(np.int32)
    if int(select.sum()) != n:
        return None
    _, U, _, _, m, _, _, info = lapack.dtrsen(select, T, U, job="N", overwrite_t=1,
                                              overwrite_q=1)
    if info != 0 or m != n:
        return None
    return np.asarray(U)


def _schur_care(prob: LqrProblem, Rinv: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Riccati solution from the ordered Schur form of the scaled Hamiltonian, or None."""
    A, B, Q, N = prob.A, prob.B, prob.Q, prob.N
    n = A.shape[0]
    t = state_scales(prob)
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
    H = np.empty((2 * n, 2 * n), order="F")
    H[:n, :n] = Ah
    H[:n, n:] = -BRB
    H[n:, :n] = -Qh
    H[n:, n:] = -Ah.T
    if not np.isfinite(H.sum()):
        return None
    U = _stable_schur(H)
    if U is None:
        return None
    U11, U21 = U[:n, :n], U[n:, :n]
    try:
        Ps = np.linalg.solve(U11.T, U21.T).T
    except np.linalg.LinAlgError:
        return None
    Ps = 0.5 * (Ps + Ps.T)
    P = Ps / t[:, None] / t[None, :]
    return P


def safe_norm(M: NDArray[np.float64]) -> float:
    """Frobenius norm of ``M`` that does not overflow while the norm itself is finite
    (``M`` scaled by its largest entry first); inf or NaN for a non-finite ``M``."""
    m = float(np.abs(M).max()) if M.size else 0.0
    if not 0.0 < m < math.inf:
        return m
    return m * float(np.linalg.norm(M / m))


def _residual(prob: LqrProblem, P: NDArray[np.float64], Rinv: NDArray[np.float64]) -> float:
    A, B, Q, N = prob.A, prob.B, prob.Q, prob.N
    PBN = P @ B + N
    AP = A.T @ P
    res = AP + AP.T - PBN @ Rinv @ PBN.T + Q
    scale = max(safe_norm(Q), safe_norm(AP), 1e-300)
    return safe_norm(res) / scale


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
    Rinv = check_problem(prob)
    # extreme weights (Q = 1e304) over- or underflow inside the solvers: every result below
    # is checked (finite, small residual, stable), so the floating-point warnings say nothing
    with np.errstate(all="ignore"):
        P = _schur_care(prob, Rinv) if fast else None
        if P is None or not np.isfinite(P.sum()) or not _residual(prob, P, Rinv) <= 1e-9:
            try:
                P = sla.solve_continuous_are(prob.A, prob.B, prob.Q, prob.R, s=prob.N)
            except (np.linalg.LinAlgError, ValueError) as exc:
                raise DesignError(
                    f"the Riccati equation has no stabilising solution: {exc}") from None
        K = Rinv @ (prob.B.T @ P + prob.N.T)
        if not np.isfinite(K.sum()):
            raise DesignError("the Riccati solution is not finite")
        eig, vec = np.linalg.eig(prob.A - prob.B @ K)
    if np.max(eig.real) >= 0:
        raise DesignError(
            f"the design does not stabilise the plant (spectral abscissa {np.max(eig.real):.3g})"
        )
    return K, P, eig, vec
