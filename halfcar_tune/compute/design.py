"""LQR designs of the paper: CM (Eq. 6 to 8) and ADM (Eq. 11 to 19), via Bryson's rule.

Weights become matrices by Bryson's rule (docs/paper-notes.md §10): ``Q_ii = w_i / limit_i^2``
on the six displacement states, ``R = diag(w_f / f_limit^2)`` and
``S = diag(w_acc / acc_limit^2)``. ADM is implemented in the general output-weighted form of
MATLAB's ``lqry``: for a weighted output ``z = Cz x + Dz u`` the cost ``z' S z`` adds
``Cz' S Cz`` to Q, ``Cz' S Dz`` as the cross term N and ``Dz' S Dz`` to R. For the passenger
accelerations ``Dz = 0`` and the result is Eq. (19), ``Qn = Q + v1' S1 v1 + v2' S2 v2``, with
``v1``, ``v2`` the model's acceleration rows, not the printed Eq. (16) (§3).

The Riccati equation (docs/paper-notes.md §2:
``A'P + PA - (PB + N) R^-1 (B'P + N') + Q = 0``) is solved on diagonally scaled states from
the stable invariant subspace of the Hamiltonian. A design of the half-car (:func:`design`,
the search's inner loop) takes that subspace from one eigen-decomposition of the Hamiltonian
(LAPACK ``dgeev``): its stable eigenvectors ``[U1; U2]`` give ``P = U2 U1^-1`` and, since
``(A - B K) U1 = U1 Lambda``, the closed loop's eigenvalues and eigenvectors (and their
inverse) as well, which the modal covariance needs next; everything that does not depend on
the weights (the scaling, the scaled ``A`` and ``B``, the stabilisability) is computed once per
plant. A general problem (:func:`lqr`) uses the ordered real Schur form of the Hamiltonian
(``dgees`` and ``dtrsen``). Both agree with :func:`scipy.linalg.solve_continuous_are` to better
than 1e-8 relative in ``K`` on the test designs (1.8e-9 at worst over 1200 designs in the
search box and at its corners); a solution is accepted only when its residual is small (and,
for the eigenvectors, when they satisfy ``(A - B K) V = V Lambda`` to a small backward error
and prove the loop stable by the Bauer-Fike bound), and otherwise the next solver is used:
Schur form, then scipy. :func:`design_many` runs the fast path on a stack of weight sets (the
points of a finite-difference gradient).

The general Riccati solver, the problem's checks and the scaling the fast path shares with it
are :mod:`halfcar_tune.compute.riccati`'s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from operator import attrgetter
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from halfcar_tune.compute.riccati import (
    LqrProblem,
    lqr,
    safe_norm,
    stabilisable,
    state_scales,
)
from halfcar_tune.errors import DesignError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Limits, VelocityWeights, Weights
from halfcar_tune.model.vehicle import COORDINATES, HalfCar

__all__ = ["METHODS", "Design", "bryson", "design", "design_many", "lqr_problem"]

Method = Literal["passive", "cm", "adm"]
CArray = NDArray[np.complex128]
METHODS: tuple[str, ...] = ("passive", "cm", "adm")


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
    """Right eigenvectors of ``A - B K``, one per column, of unit norm."""
    eigvecs_inv: NDArray[np.complex128] | None = None
    """Inverse of :attr:`eigvecs` when the solver had it at hand (None otherwise)."""

    @property
    def spectral_abscissa(self) -> float:
        """Largest real part of the closed-loop eigenvalues [1/s]."""
        return float(self.eigvals.real.max())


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
    q, r, s = _bryson_diagonals(weights, limits, velocity_weights)
    return np.diag(q), np.diag(r), np.diag(s)


_WEIGHTS = attrgetter(*TABLE3_VARIABLES)
# Table 3 order: the six displacements, the two accelerations, the two forces
_DISPLACEMENTS, _ACCELERATIONS, _FORCES = slice(0, 6), slice(6, 8), slice(8, 10)
if (TABLE3_VARIABLES[_DISPLACEMENTS] != COORDINATES
        or TABLE3_VARIABLES[_ACCELERATIONS] != ("xp1_acc", "xp2_acc")
        or TABLE3_VARIABLES[_FORCES] != ("f1", "f2")):
    raise ImportError("design.py assumes the Table 3 order of TABLE3_VARIABLES")


@lru_cache(maxsize=64)
def _squared_limits(limits: Limits) -> tuple[float, ...]:
    """``limit_i^2`` in :data:`TABLE3_VARIABLES` order [SI unit^2] (cached per limits)."""
    return tuple(float(v) * float(v) for v in _WEIGHTS(limits))


@lru_cache(maxsize=64)
def _velocity_diagonal(velocity_weights: VelocityWeights | None) -> tuple[float, ...]:
    """The rate states' Q entries [1/(m/s)^2, 1/(rad/s)^2] (cached per weights object)."""
    if velocity_weights is None:
        return (0.0,) * len(COORDINATES)
    return velocity_weights.as_tuple()


def _bryson_diagonals(
    weights: Weights, limits: Limits, velocity_weights: VelocityWeights | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The diagonals of :func:`bryson`'s Q (12), R (2) and S (2), same units."""
    ratio = np.array(_WEIGHTS(weights), dtype=float) / np.array(_squared_limits(limits))
    q = np.concatenate([ratio[_DISPLACEMENTS], _velocity_diagonal(velocity_weights)])
    return q, ratio[_FORCES].copy(), ratio[_ACCELERATIONS].copy()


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


@dataclass(frozen=True, eq=False)
class _CarFactors:
    """What every design of one half-car shares, whatever the weights."""

    car: HalfCar
    """The plant (held, so that the cache key ``id(car)`` stays its own)."""
    structured: bool
    """The seats carry no actuator (``Dz = 0``), so ADM has no cross term ``N``."""
    usable: bool
    """The plant is stabilisable and the factors below are finite (else the general solver
    is used, which says why no design exists)."""
    t: NDArray[np.float64]
    """State scaling ``x = diag(t) xs`` (:func:`_scales`)."""
    t_col: NDArray[np.float64]
    """``t`` as a column, ``t[:, None]``."""
    neg_tt: NDArray[np.float64]
    """``-outer(t, t)``: ``Qs = Q * tt``."""
    half_inv_tt: NDArray[np.float64]
    """``0.5 / outer(t, t)``: ``P = Ps / tt``, symmetrised."""
    Q_basis: NDArray[np.float64]
    """``Q = [s1, s2, q_1 .. q_n] @ Q_basis`` (flattened): the two passenger-acceleration
    terms ``outer(cz_k, cz_k)`` and the ``n`` diagonal unit matrices, rows of ``n^2``."""
    BsT: NDArray[np.float64]
    """``Bs'``: ``K = R^-1 Bs' Ps diag(t)^-1``."""
    neg_BB: NDArray[np.float64]
    """``-outer(bs_j, bs_j)`` per actuator, flattened, with ``bs_j`` the scaled input columns:
    ``-Bs R^-1 Bs' = (1 / r) @ neg_BB`` for a diagonal ``R``."""
    H0: NDArray[np.float64]
    """The scaled Hamiltonian's weight-free blocks, ``[[As, 0], [0, -As']]``."""
    N0: NDArray[np.float64]
    """A zero cross term, n x m (read-only, shared by the problems built here)."""


_FACTORS: dict[int, _CarFactors] = {}


def _car_factors(car: HalfCar) -> _CarFactors:
    """The weight-independent parts of :func:`_fast_lqr` for ``car`` (cached per object)."""
    f = _FACTORS.get(id(car))
    if f is not None and f.car is car:
        return f
    A, B = car.A, car.B
    n, m = B.shape
    Cz = car.passenger_acceleration_rows
    Dz = B[[car.index("xp1_dot"), car.index("xp2_dot")], :]
    N0 = np.zeros((n, m))
    N0.flags.writeable = False
    with np.errstate(all="ignore"):  # an extreme plant (a mass of 1e308 kg) under/overflows
        t = state_scales(LqrProblem(A, B, np.zeros((n, n)), np.eye(m), N0))
        tt = np.outer(t, t)
        As = A * (1 / t)[:, None] * t[None, :]
        Bs = B * (1 / t)[:, None]
        H0 = np.zeros((2 * n, 2 * n), order="F")  # dgeev overwrites a Fortran copy
        H0[:n, :n] = As
        H0[n:, n:] = -As.T
        basis = np.stack([*(np.outer(c, c).ravel() for c in Cz),
                          *(np.diag(e).ravel() for e in np.eye(n))])
        neg_BB = np.stack([-np.outer(b, b).ravel() for b in Bs.T])
        half_inv_tt = 0.5 / tt
    finite = all(np.isfinite(a).all() for a in (t, tt, half_inv_tt, H0, basis, neg_BB))
    f = _CarFactors(
        car=car, structured=not Dz.any(),
        usable=finite and stabilisable(A.tobytes(), B.tobytes(), n, m), t=t,
        t_col=t[:, None], neg_tt=-tt, half_inv_tt=half_inv_tt, Q_basis=basis,
        BsT=np.ascontiguousarray(Bs.T), neg_BB=neg_BB, H0=H0, N0=N0,
    )
    if len(_FACTORS) > 64:
        _FACTORS.clear()
    _FACTORS[id(car)] = f
    return f


_RESIDUAL_TOL = 1e-9
"""Largest relative Riccati residual accepted from a fast solver."""
_EIGEN_TOL = 1e-10
"""Largest backward error ``||(A - B K) V - V Lambda||_F / ||A - B K||_F`` (unit-norm ``V``)
accepted for the closed-loop eigenpairs taken from the Hamiltonian (measured at most 3e-12
over 1200 designs in the search box and at its corners)."""


_PAIRINGS: dict[bytes, tuple[CArray, CArray] | None] = {}


def _pairing(signs: NDArray[np.float64]) -> tuple[CArray, CArray] | None:
    """``(J, J^-1)`` turning LAPACK's real eigenvector storage into complex eigenvectors:
    for a conjugate pair at columns ``k, k+1`` (``signs`` of the imaginary parts ``+1, -1``)
    LAPACK stores the real and the imaginary part, and ``[re, im] @ [[1, 1], [i, -i]]`` are
    the eigenvectors; a real eigenvalue keeps its column. None when ``signs`` are not such
    pairs. Cached by pattern (designs of one plant share a few)."""
    key = signs.tobytes()
    if key in _PAIRINGS:
        return _PAIRINGS[key]
    n = signs.size
    J = np.eye(n, dtype=complex)
    Jinv = np.eye(n, dtype=complex)
    out: tuple[CArray, CArray] | None = (J, Jinv)
    k = 0
    while k < n:
        if signs[k] > 0 and k + 1 < n and signs[k + 1] < 0:
            J[k:k + 2, k:k + 2] = [[1, 1], [1j, -1j]]
            Jinv[k:k + 2, k:k + 2] = [[0.5, -0.5j], [0.5, 0.5j]]
            k += 2
        elif signs[k] == 0:
            k += 1
        else:
            out = None
            break
    if len(_PAIRINGS) > 256:
        _PAIRINGS.clear()
    _PAIRINGS[key] = out
    return out


def _fast_lqr(
    f: _CarFactors, prob: LqrProblem, rinv: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], CArray, CArray, CArray] | None:
    """``K, P, eigvals, eigvecs, eigvecs^-1`` of a problem with ``N = 0`` and
    ``R = diag(1 / rinv)`` from one eigen-decomposition of the scaled Hamiltonian, or None
    when it fails its checks (a Riccati residual above :data:`_RESIDUAL_TOL`, eigenpairs of
    ``A - B K`` with a backward error above :data:`_EIGEN_TOL`, or a closed loop whose
    stability those eigenvalues do not prove).

    The stable eigenvectors ``[U1; U2]`` of ``H = [[As, -Bs R^-1 Bs'], [-Qs, -As']]`` span
    its stable invariant subspace, so ``Ps = U2 U1^-1``; in LAPACK's real storage (real and
    imaginary parts of each conjugate pair) ``U`` is a real basis of that subspace and the
    solve is real. The same ``U1`` diagonalises the closed loop, ``(As - Bs Ks) U1 =
    U1 Lambda``, so that the eigenvectors ``diag(t) U1 J`` (normalised, :func:`_pairing`) and
    their inverse come at no further decomposition. ``K`` is ``R^-1 Bs' Ps`` with the
    unsymmetrised ``Ps``, so that those eigenpairs belong to ``A - B K`` to working precision
    (ten times closer than with the symmetrised ``Ps``, from which ``K`` differs by rounding);
    ``P`` is symmetrised.
    """
    n = f.t.size
    A, B, Q = prob.A, prob.B, prob.Q
    H = f.H0.copy(order="F")
    H[:n, n:] = (rinv @ f.neg_BB).reshape(n, n)
    np.multiply(Q, f.neg_tt, out=H[n:, :n])
    if not math.isfinite(H.sum()):
        return None
    wr, wi, _, vr, info = lapack.dgeev(H, compute_vl=0, overwrite_a=1)
    if info != 0:
        return None
    stable = np.flatnonzero(wr < 0.0)
    if stable.size != n:
        return None
    U = vr[:, stable]
    U1 = U[:n]
    lu, piv, info = lapack.dgetrf(U1)
    if info != 0:
        return None
    U1inv, info = lapack.dgetri(lu, piv)
    if info != 0:
        return None
    Ps = U[n:] @ U1inv
    P = (Ps + Ps.T) * f.half_inv_tt
    PB = P @ B
    AP = A.T @ P
    res = AP + AP.T - (PB * rinv) @ PB.T + Q
    scale = max(safe_norm(Q), safe_norm(AP), 1e-300)
    if not safe_norm(res) <= _RESIDUAL_TOL * scale:  # also catches NaN
        return None
    K = (f.BsT @ Ps) * (rinv[:, None] / f.t)
    # the closed loop's eigenpairs in the original states, of unit norm, and the inverse
    w = wi[stable]
    pairing = _pairing(np.sign(w))
    if pairing is None:
        return None
    J, Jinv = pairing
    lam = wr[stable] + 1j * w
    V = (U1 @ J) * f.t_col
    norm = np.sqrt(np.einsum("ij,ij->j", V.conj(), V).real)
    V /= norm
    Vinv = (Jinv @ U1inv) * (norm[:, None] / f.t)
    Acl = A - B @ K
    err = float(np.linalg.norm(Acl @ V - V * lam))
    # Bauer-Fike: the eigenvalues of A - B K lie within cond(V) err of lam
    if not (err <= _EIGEN_TOL * float(np.linalg.norm(Acl))
            and lam.real.max() + math.sqrt(n) * float(np.linalg.norm(Vinv)) * err < 0.0):
        return None
    return K, P, lam, V, Vinv


def _weighted_problem(f: _CarFactors, method: str, weights: Weights, limits: Limits,
                      velocity_weights: VelocityWeights | None
                      ) -> tuple[LqrProblem, NDArray[np.float64] | None]:
    """The CM or ADM problem on a car with ``Dz = 0`` (so ``N = 0``), the problem of
    :func:`lqr_problem` (equal to it to rounding), and ``R^-1``'s diagonal [N^2] when the
    fast solver's assumptions hold (else None)."""
    # w / limit^2 (a limit whose square underflows makes the weight infinite, as in bryson)
    values = [w / l2 if l2 else math.inf
              for w, l2 in zip(_WEIGHTS(weights), _squared_limits(limits), strict=True)]
    for name, v, w in zip(TABLE3_VARIABLES, values, _WEIGHTS(weights), strict=True):
        if not math.isfinite(v):  # named here, before a matmul of inf x 0 warns of NaN
            raise DesignError(f"weights: {name} = {w:g} over its limit squared is not a finite "
                              "number (more than about 1.8e308): no design")
    q = [*values[_DISPLACEMENTS], *_velocity_diagonal(velocity_weights)]
    s1, s2 = values[_ACCELERATIONS]
    r1, r2 = values[_FORCES]
    n = len(q)
    if method == "adm":
        Q = (np.array([s1, s2, *q]) @ f.Q_basis).reshape(n, n)
    else:
        Q = np.diag(q)
    prob = LqrProblem(f.car.A, f.car.B, Q, np.array([[r1, 0.0], [0.0, r2]]), f.N0)
    # the assumptions that lqr() checks, here structurally: R = diag(r) > 0, and
    # Q = diag(q) + Cz' S Cz >= 0 for finite q, s >= 0 (the weights are validated >= 0)
    if (f.usable and math.isfinite(sum(values)) and min(values) >= 0.0
            and min(r1, r2) > 1e-14 * max(r1, r2)):
        return prob, np.array([1.0 / r1, 1.0 / r2])
    return prob, None


def _structured_design(f: _CarFactors, method: str, weights: Weights, limits: Limits,
                       velocity_weights: VelocityWeights | None, fast: bool) -> Design:
    """:func:`design` of a CM or ADM problem on a car with ``Dz = 0``: solved by
    :func:`_fast_lqr` when fast and its checks pass, else by :func:`lqr`."""
    prob, rinv = _weighted_problem(f, method, weights, limits, velocity_weights)
    if fast and rinv is not None:
        with np.errstate(all="ignore"):  # extreme weights over/underflow; checked, see lqr
            out = _fast_lqr(f, prob, rinv)
        if out is not None:
            K, P, eig, vec, inv = out
            return Design(method, K, P, prob, eig, vec, inv)
    K, P, eig, vec = lqr(prob, fast=fast)
    return Design(method, K, P, prob, eig, vec)


_Solution = tuple[NDArray[np.float64], NDArray[np.float64], CArray, CArray, CArray]
"""``K, P, eigvals, eigvecs, eigvecs^-1`` of a fast solve."""


def _fast_lqr_many(f: _CarFactors, probs: list[LqrProblem], rinvs: NDArray[np.float64]
                   ) -> list[_Solution | None]:
    """:func:`_fast_lqr` of several problems at once: the same computation and checks on a
    stack (``numpy.linalg.eig`` and ``inv`` loop over it in C), so that the Python around
    LAPACK is paid once for all. ``rinvs``: one row of ``R^-1``'s diagonal per problem. An
    entry is None where a check fails (or the whole batch, if LAPACK fails on one)."""
    n, m = f.t.size, len(probs)
    A, B = f.car.A, f.car.B
    Q = np.stack([p.Q for p in probs])
    H = np.broadcast_to(f.H0, (m, 2 * n, 2 * n)).copy()
    H[:, :n, n:] = (rinvs @ f.neg_BB).reshape(m, n, n)
    H[:, n:, :n] = Q * f.neg_tt
    fail: list[_Solution | None] = [None] * m
    if not math.isfinite(H.sum()):
        return fail
    try:
        lam, U = np.linalg.eig(H)
    except np.linalg.LinAlgError:
        return fail
    order = np.argsort(lam.real, axis=1, kind="stable")[:, :n]
    ok = np.count_nonzero(lam.real < 0.0, axis=1) == n
    lam = np.take_along_axis(lam, order, axis=1)
    U = np.take_along_axis(U, order[:, None, :], axis=2)
    U1 = U[:, :n]
    try:
        U1inv = np.linalg.inv(U1)
    except np.linalg.LinAlgError:
        return fail
    Ps = (U[:, n:] @ U1inv).real
    P = (Ps + Ps.transpose(0, 2, 1)) * f.half_inv_tt
    PB = P @ B
    AP = A.T @ P
    res = AP + AP.transpose(0, 2, 1) - (PB * rinvs[:, None, :]) @ PB.transpose(0, 2, 1) + Q
    scale = np.maximum(np.maximum(np.linalg.norm(Q, axis=(1, 2)),
                                  np.linalg.norm(AP, axis=(1, 2))), 1e-300)
    ok &= np.linalg.norm(res, axis=(1, 2)) <= _RESIDUAL_TOL * scale
    K = (f.BsT @ Ps) * (rinvs[:, :, None] / f.t)
    V = U1 * f.t_col
    norm = np.sqrt(np.einsum("bij,bij->bj", V.conj(), V).real)
    V /= norm[:, None, :]
    Vinv = U1inv * (norm[:, :, None] / f.t)
    Acl = A - B @ K
    err = np.linalg.norm(Acl @ V - V * lam[:, None, :], axis=(1, 2))
    ok &= err <= _EIGEN_TOL * np.linalg.norm(Acl, axis=(1, 2))
    ok &= lam.real.max(axis=1) + math.sqrt(n) * np.linalg.norm(Vinv, axis=(1, 2)) * err < 0.0
    return [(K[i], P[i], lam[i], V[i], Vinv[i]) if ok[i] else None for i in range(m)]


def design_many(car: HalfCar, *, method: str, weights: Sequence[Weights], limits: Limits,
                velocity_weights: VelocityWeights | None = None) -> list[Design | None]:
    """:func:`design` of several weight sets at once, for nearby designs such as the points
    of a finite-difference gradient: the same numbers to rounding, in about half the time
    per design.

    Returns
    -------
    list
        One entry per weight set: its design, or None where the batched fast path did not
        give one (compute that design alone, with :func:`design`, which raises or falls back
        as usual).
    """
    if method not in ("cm", "adm"):
        raise DesignError(f"design_many designs cm or adm, not {method!r}")
    f = _car_factors(car)
    out: list[Design | None] = [None] * len(weights)
    if not f.structured:
        return out
    problems = [_weighted_problem(f, method, w, limits, velocity_weights) for w in weights]
    todo = [i for i, (_, rinv) in enumerate(problems) if rinv is not None]
    if not todo:
        return out
    probs = [problems[i][0] for i in todo]
    rinvs = np.stack([problems[i][1] for i in todo])  # type: ignore[misc]
    with np.errstate(all="ignore"):  # a failing entry is recomputed alone, which warns
        solved = _fast_lqr_many(f, probs, rinvs)
    for i, prob, sol in zip(todo, probs, solved, strict=True):
        if sol is not None:
            K, P, eig, vec, inv = sol
            out[i] = Design(method, K, P, prob, eig, vec, inv)
    return out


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
    f = _car_factors(car)
    if f.structured:
        return _structured_design(f, method, weights, limits, velocity_weights, fast)
    Q, R, S = bryson(weights, limits, velocity_weights)
    prob = lqr_problem(car, Q, R, S if method == "adm" else None)
    K, P, eig, vec = lqr(prob, fast=fast)
    return Design(method, K, P, prob, eig, vec)
