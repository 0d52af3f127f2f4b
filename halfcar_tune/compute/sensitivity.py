"""Exact derivatives of every x90 with respect to the ten log10 design weights.

A design's x90 depend on its weights through two linear-algebra steps, each differentiated
here in closed form (the notation of :mod:`~halfcar_tune.compute.design` and
:mod:`~halfcar_tune.compute.evaluate`).

**The gain.** Bryson's rule makes ``Q``, ``R`` and ``N`` linear in the weights ``w`` (``N``
is ``Cz' S Dz``, zero on the paper's car, whose seats carry no actuator), and with
``w_i = 10^x_i`` the derivative along ``x_i`` is ``ln(10) w_i d/dw_i``: the term of ``w_i`` in
``Q``, ``R``, ``N`` times ``ln 10``. Differentiating the Riccati equation
``A'P + PA - (PB + N) R^-1 (B'P + N') + Q = 0`` with ``K = R^-1 (B'P + N')``, and using
``d(R^-1) = -R^-1 dR R^-1``, so that ``d[(PB + N) R^-1 (B'P + N')] = (dP B + dN) K +
K' (B' dP + dN') - K' dR K``, gives the Lyapunov equation

    ``Acl' dP + dP Acl + (dQ - dN K - K' dN' + K' dR K) = 0``,   ``Acl = A - B K``,

and ``dK = R^-1 (B' dP + dN' - dR K)``. In the closed loop's eigenbasis ``Acl = V L V^-1``
(the design has it), ``V^T dP V`` (plain transpose) is the right-hand side ``V^T M V``
divided entry by entry by ``-(l_a + l_b)``: the ten directions are one stacked product.

**The covariance.** The augmented closed loop ``A_aug(K) X + X A_aug' + W E E' = 0`` gives
``A_aug dX + dX A_aug' + dA X + X dA' = 0`` where ``dA = -B dK`` sits in the plant block
alone. In the modal coordinates of the cascade (input block, plant, Wk filters) that
:func:`~halfcar_tune.compute.evaluate._modal_variances` uses, ``dA`` becomes
``D = Vp^-1 (-B dK) Vp`` and the right-hand side has only the blocks ``D X_pk`` (and their
transposes), so ``dX`` follows by the same block elimination as ``X``, with ``D X_pp`` and
``D X_pw`` added where the noise term stood, and the same divisors. An output variance
``y_j = c_j X c_j'`` has ``dy_j = c_j dX c_j' + 2 dc_j X c_j'``, the second term for the
force rows only (``c = -K``). ``x90 = LAMBDA90 sqrt(y)``, so ``dx90 = x90 dy / (2 y)``.

Forward, not adjoint: the forward sensitivity needs one ``dX`` per direction (ten), an
adjoint one ``Y_j`` per output wanted (twelve with the raw comfort measure: the ten Table 3
responses and the two tyre deflections; fourteen with the Wk pair), and in the known
eigenbasis both are the same kind of stacked products, so the ten directions are the
cheaper and give every output at once. ``dA`` has rank two (``D = -(Vp^-1 B)(dK Vp)``),
which the products use, and the directions are laid side by side so that each product is
one matrix product per condition. The Wk blocks of ``dX`` (more than half of the work) are
solved only when the Wk-weighted rows are wanted. Measured on the default scenario, one
call costs 1.5 to 1.8 evaluations (design and covariance), against about 6 for the
11-point forward difference it replaces; on the twelve conditions of ``paper-robust``, 1.3
to 1.8 robust evaluations against about 11.

On a scenario with operating conditions the gain (and so ``dK``) is made once on the
nominal plant and the covariance sensitivity is solved on each condition's plant, every
condition's modal data stacked, so that the conditions too are one batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import VARIABLES, Augmented
from halfcar_tune.compute.design import CArray, Design
from halfcar_tune.compute.evaluate import LAMBDA90, Plant, make_design
from halfcar_tune.compute.riccati import LqrProblem
from halfcar_tune.compute.robust import RobustPlant
from halfcar_tune.errors import DesignError, EvaluationError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Limits, Weights
from halfcar_tune.model.vehicle import HalfCar

__all__ = ["X90Sensitivity", "gain_sensitivity", "weight_directions", "x90_gain_sensitivity",
           "x90_sensitivity"]

LN10 = math.log(10.0)
_COND_LIMIT = 1e7
"""Largest entry of ``V^-1`` (unit-norm eigenvectors) trusted, the evaluation's own test:
beyond it the evaluation uses Bartels-Stewart and no sensitivity is given here."""


@dataclass(frozen=True)
class X90Sensitivity:
    """x90 of every response on every condition and their derivatives along the ten
    ``log10`` weights (the last axis of the Jacobians, in
    :data:`~halfcar_tune.model.scenario.TABLE3_VARIABLES` order)."""

    names: tuple[str, ...]
    """Condition names, the nominal first (``("nominal",)`` on a nominal plant)."""
    x90: NDArray[np.float64]
    """(conditions, 16): x90 of :data:`~halfcar_tune.compute.augmented.VARIABLES` [SI unit of
    each: m, rad, m/s^2, N]."""
    jacobian: NDArray[np.float64]
    """(conditions, 16, 10): ``d x90 / d log10 w`` [SI unit per decade of weight]."""
    gain: NDArray[np.float64]
    """(2, 12): the nominal design's gain ``K`` [N per state unit]."""
    gain_jacobian: NDArray[np.float64]
    """(10, 2, 12): ``dK / d log10 w`` [N per state unit per decade]."""

    def of(self, condition: int, variable: str) -> tuple[float, NDArray[np.float64]]:
        """x90 [SI unit] of ``variable`` on condition number ``condition`` and its
        gradient (10,) [SI unit per decade]."""
        j = VARIABLES.index(variable)
        return float(self.x90[condition, j]), self.jacobian[condition, j]


_UNIT_DIRECTIONS: dict[tuple[int, str], tuple[HalfCar, NDArray[np.float64],
                                             NDArray[np.float64], NDArray[np.float64]]] = {}


def _unit_directions(car: HalfCar, method: str
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``dQ, dR, dN`` per unit of each Bryson ratio ``w_i / limit_i^2`` (cached per car
    object and method)."""
    hit = _UNIT_DIRECTIONS.get((id(car), method))
    if hit is not None and hit[0] is car:
        return hit[1:]
    n, m = car.B.shape
    dQ = np.zeros((10, n, n))
    dR = np.zeros((10, m, m))
    dN = np.zeros((10, n, m))
    for i in range(6):  # the displacements, states 0..5 (design.py checks the order)
        dQ[i, i, i] = 1.0
    if method == "adm":
        Cz = car.passenger_acceleration_rows
        Dz = car.B[[car.index("xp1_dot"), car.index("xp2_dot")], :]
        for k in range(2):
            dQ[6 + k] = np.outer(Cz[k], Cz[k])
            dR[6 + k] = np.outer(Dz[k], Dz[k])
            dN[6 + k] = np.outer(Cz[k], Dz[k])
    elif method != "cm":
        raise DesignError(f"weight_directions: method cm or adm, not {method!r}")
    for j in range(2):
        dR[8 + j, j, j] = 1.0
    if len(_UNIT_DIRECTIONS) > 64:
        _UNIT_DIRECTIONS.clear()
    _UNIT_DIRECTIONS[(id(car), method)] = (car, dQ, dR, dN)
    return dQ, dR, dN


def weight_directions(car: HalfCar, method: str, weights: Weights, limits: Limits
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``dQ, dR, dN`` along each ``log10`` weight, for Bryson's rule and the problem of
    :func:`~halfcar_tune.compute.design.lqr_problem`: ``ln(10) w_i / limit_i^2`` times the
    matrix that ratio multiplies (the velocity weights are constants).

    Parameters
    ----------
    car : HalfCar
        The plant (its passenger-acceleration rows ``Cz`` and their input part ``Dz``).
    method : {"cm", "adm"}
        ``cm`` ignores the acceleration weights (zero directions).
    weights, limits
        Bryson's rule inputs, in :data:`~halfcar_tune.model.scenario.TABLE3_VARIABLES`
        order.

    Returns
    -------
    dQ : ndarray (10, 12, 12)
        [1/state unit^2 per decade].
    dR : ndarray (10, 2, 2)
        [1/N^2 per decade].
    dN : ndarray (10, 12, 2)
        [1/(state unit N) per decade]; zero unless the seats carry an actuator (``Dz != 0``).
    """
    dQ1, dR1, dN1 = _unit_directions(car, method)
    values = np.array([getattr(weights, v) for v in TABLE3_VARIABLES], dtype=float)
    limit = np.array([getattr(limits, v) for v in TABLE3_VARIABLES], dtype=float)
    scale = (LN10 * values / (limit * limit))[:, None, None]  # ln(10) w_i / limit_i^2
    return dQ1 * scale, dR1 * scale, dN1 * scale


def _inverse(V: CArray, V_inv: CArray | None) -> CArray:
    """``V^-1``, computed when not given; raises when the eigenbasis is not trusted."""
    if V_inv is None:
        try:
            V_inv = np.asarray(np.linalg.inv(V), dtype=complex)
        except np.linalg.LinAlgError:
            raise EvaluationError("the closed-loop eigenvectors are singular") from None
    if not np.abs(V_inv).max() <= _COND_LIMIT:
        raise EvaluationError("the closed-loop eigenvectors are too ill-conditioned for the "
                              "modal sensitivity")
    return V_inv


def gain_sensitivity(prob: LqrProblem, K: NDArray[np.float64], eig: tuple[CArray, CArray],
                     dQ: NDArray[np.float64], dR: NDArray[np.float64],
                     dN: NDArray[np.float64], *, eigvecs_inv: CArray | None = None
                     ) -> NDArray[np.float64]:
    """``dK`` of the LQR gain along stacked directions ``(dQ, dR, dN)`` (see the module
    docstring for the derivation).

    Parameters
    ----------
    prob : LqrProblem
        The solved problem (``A, B, R, N`` are read).
    K : ndarray (m, n)
        Its gain ``R^-1 (B'P + N')`` [input unit per state unit].
    eig : (eigenvalues, eigenvectors) of ``A - B K``
        The closed loop's eigen-decomposition (a design's ``eigvals, eigvecs``).
    dQ, dR, dN : ndarray (d, n, n), (d, m, m), (d, n, m)
        Derivatives of ``Q, R, N`` along ``d`` directions.
    eigvecs_inv : ndarray (n, n), optional
        ``eig``'s inverse eigenvectors, if at hand.

    Returns
    -------
    ndarray (d, m, n)
        ``dK`` per direction.

    Raises
    ------
    EvaluationError
        The eigenvectors are singular or too ill-conditioned.
    """
    lam, V = eig
    V_inv = _inverse(V, eigvecs_inv)
    M = dQ + K.T @ dR @ K
    if dN.any():
        NK = dN @ K
        M = M - NK - NK.transpose(0, 2, 1)
    # V' dP V = -(V' M V) / (l_a + l_b), dP = V^-T (V' dP V) V^-1
    dPt = (V.T @ M @ V) / -(lam[:, None] + lam[None, :])
    dP = (V_inv.T @ dPt @ V_inv).real
    dP = 0.5 * (dP + dP.transpose(0, 2, 1))
    rhs = prob.B.T @ dP + dN.transpose(0, 2, 1) - dR @ K
    d = np.diag(prob.R)
    if np.count_nonzero(prob.R) == np.count_nonzero(d):
        return np.asarray(rhs / d[:, None], dtype=float)
    return np.asarray(np.linalg.solve(prob.R, rhs), dtype=float)


@dataclass(frozen=True, eq=False)
class _Stack:
    """Every condition's :class:`~halfcar_tune.compute.augmented.ModalData`, stacked along a
    leading axis (the shapes agree: one Pade order, one Wk filter)."""

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    W: NDArray[np.float64]
    var_ii: NDArray[np.float64]
    M_ip: CArray
    H_wp_H: CArray
    neg_lam_i: CArray
    conj_lam_w: CArray
    neg_D_iw: CArray
    C_p0: NDArray[np.float64]
    GE_p: CArray
    C_i_rows: CArray
    HG_w: CArray
    rows_i: NDArray[np.intp] | slice
    rows_w: NDArray[np.intp] | slice
    force_rows: list[int]


def _stack(augs: tuple[Augmented, ...]) -> _Stack:
    first = augs[0]
    n = first.n_plant
    for a in augs[1:]:
        if (a.modal.M_ip.shape != first.modal.M_ip.shape
                or a.modal.HG_w.shape != first.modal.HG_w.shape
                or str(a.modal.rows_i) != str(first.modal.rows_i)
                or str(a.modal.rows_w) != str(first.modal.rows_w)
                or a.force_rows != first.force_rows):
            raise EvaluationError("the conditions' augmented plants differ in structure")

    def st(name: str) -> Any:
        return np.stack([getattr(a.modal, name) for a in augs])

    return _Stack(
        A=np.stack([a.A[:n, :n] for a in augs]), B=np.stack([a.B[:n] for a in augs]),
        W=np.array([a.W for a in augs]), var_ii=st("var_ii"), M_ip=st("M_ip"),
        H_wp_H=st("H_wp_H"), neg_lam_i=st("neg_lam_i"), conj_lam_w=st("conj_lam_w"),
        neg_D_iw=st("neg_D_iw"), C_p0=st("C_p0"), GE_p=st("GE_p"), C_i_rows=st("C_i_rows"),
        HG_w=st("HG_w"), rows_i=first.modal.rows_i, rows_w=first.modal.rows_w,
        force_rows=list(first.force_rows),
    )


@lru_cache(maxsize=16)
def _plant_stack(plants: tuple[Plant, ...]) -> _Stack:
    return _stack(tuple(p.aug for p in plants))


def _covariance_sensitivity(s: _Stack, K: NDArray[np.float64], dK: NDArray[np.float64],
                            lam: CArray, Vp: CArray, Vp_inv: CArray, *, wk: bool
                            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Output variances (c, 16) [SI unit^2] of ``u = -K x`` on the stacked conditions, and
    their derivatives (c, d, 16) along the gain directions ``dK`` (d, 2, 12).

    ``lam`` (c, 12), ``Vp``, ``Vp_inv`` (c, 12, 12): each condition's closed-loop plant
    eigen-decomposition. The value is :func:`~halfcar_tune.compute.evaluate._modal_variances`
    (the same formulas on a stack); the derivative is the block elimination of the module
    docstring, ``Z`` standing for ``dX`` in modal coordinates. ``wk``: the Wk-weighted rows'
    derivatives too (they need the Wk blocks ``Z_iw``, ``Z_pw``, more than half the work;
    without, those rows are NaN).

    The plant block's change is of rank two, ``D = Vp^-1 (-B dK) Vp = -b k`` with
    ``b = Vp^-1 B`` and ``k = dK Vp``, and the directions are laid side by side,
    ``(c, rows, d, cols)``, so that every product is one matrix product per condition.
    """
    c, n = lam.shape
    nd = dK.shape[0]
    VpH = Vp.conj().transpose(0, 2, 1)
    lam_pc = lam.conj()
    F_wpH = VpH @ s.H_wp_H  # (c, 12, nw)
    FE = Vp_inv @ s.GE_p
    F_pi, e_p = FE[:, :, :-1], FE[:, :, -1]
    D_ip = s.neg_lam_i[:, :, None] - lam_pc[:, None, :]  # -(lam_i + conj lam_p)
    D_pp = -lam[:, :, None] - lam_pc[:, None, :]
    X_ip = (s.M_ip @ Vp_inv.conj().transpose(0, 2, 1)) / D_ip
    X_iw = (X_ip @ F_wpH) / s.neg_D_iw
    T = F_pi @ X_ip + e_p[:, :, None] * ((0.5 * s.W)[:, None] * e_p.conj())[:, None, :]
    X_pp = (T + T.conj().transpose(0, 2, 1)) / D_pp
    D_pw = -lam[:, :, None] - s.conj_lam_w[:, None, :]
    X_pw = (F_pi @ X_iw + X_pp @ F_wpH) / D_pw
    Cp = s.C_p0.copy()
    Cp[:, s.force_rows, :] = -K
    C_p = Cp @ Vp  # (c, 16, 12)
    C_pc = C_p.conj()
    C_ic = C_pc[:, s.rows_i]
    Mw = (Vp.transpose(0, 2, 1) @ s.HG_w).reshape(c, n, -1, X_pw.shape[2])
    var = s.var_ii + np.einsum("cij,cij->ci", C_p @ X_pp, C_pc).real
    var[:, s.rows_i] += 2.0 * np.einsum("cij,cij->ci", s.C_i_rows @ X_ip, C_ic).real
    var[:, s.rows_w] += 2.0 * np.einsum("cjrk,cjk->cr", Mw, X_pw).real
    # the sensitivity, D_d = -b k_d
    ni = X_ip.shape[1]
    b = Vp_inv @ s.B  # (c, 12, 2)
    bH = b.conj().transpose(0, 2, 1)
    k = dK.reshape(2 * nd, n) @ Vp  # (c, 2d, 12): row 2 d + r is k_d[r]
    kH = k.conj().transpose(0, 2, 1)
    # Z_ip = X_ip D^H / D_ip = -(X_ip k^H) b^H / D_ip
    Z_ip = -((X_ip @ kH).reshape(c, ni * nd, 2) @ bH).reshape(c, ni, nd, n)
    Z_ip /= D_ip[:, :, None, :]
    kX_pp = (k @ X_pp).reshape(c, nd, 2, n)

    def left_b(kX: CArray) -> CArray:
        """``b @ kX_d`` for every d: (c, d, 2, m) -> (c, 12, d, m)."""
        m = kX.shape[-1]
        return (b @ kX.transpose(0, 2, 1, 3).reshape(c, 2, nd * m)).reshape(c, n, nd, m)

    # T = F_pi Z_ip + D X_pp, Z_pp = (T + T^H) / D_pp
    Tz = (F_pi @ Z_ip.reshape(c, ni, nd * n)).reshape(c, n, nd, n) - left_b(kX_pp)
    Z_pp = (Tz + Tz.conj().transpose(0, 3, 2, 1)) / D_pp[:, :, None, :]
    dvar = np.einsum("cjdb,cjb->cdj", (C_p @ Z_pp.reshape(c, n, nd * n)).reshape(
        c, -1, nd, n), C_pc).real
    dvar[:, :, s.rows_i] += 2.0 * np.einsum("cjdb,cjb->cdj", (s.C_i_rows @ Z_ip.reshape(
        c, ni, nd * n)).reshape(c, -1, nd, n), C_ic).real
    # the force rows' own change, dc = -dK, in modal coordinates -k
    dvar[:, :, s.force_rows] -= 2.0 * np.einsum("cdrb,crb->cdr", kX_pp,
                                                C_pc[:, s.force_rows]).real
    if wk:
        nw = F_wpH.shape[2]
        Z_iw = (Z_ip.reshape(c, ni * nd, n) @ F_wpH).reshape(c, ni, nd, nw)
        Z_iw /= s.neg_D_iw[:, :, None, :]
        Z_pw = ((F_pi @ Z_iw.reshape(c, ni, nd * nw)).reshape(c, n, nd, nw)
                + (Z_pp.reshape(c, n * nd, n) @ F_wpH).reshape(c, n, nd, nw)
                - left_b((k @ X_pw).reshape(c, nd, 2, nw)))
        Z_pw /= D_pw[:, :, None, :]
        dvar[:, :, s.rows_w] += 2.0 * np.einsum("cjrk,cjdk->cdr", Mw, Z_pw).real
    else:
        dvar[:, :, s.rows_w] = np.nan
    return var, dvar


def _x90(var: NDArray[np.float64], dvar: NDArray[np.float64], rows: NDArray[np.bool_]
         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """x90 (c, 16) and ``d x90`` (c, 16, d) from variances and their derivatives (computed
    for the outputs ``rows``, NaN elsewhere)."""
    if not (np.isfinite(var).all() and np.isfinite(dvar[:, :, rows]).all()):
        raise EvaluationError("covariance or its sensitivity is not finite")
    if var.min() < -1e-9 * np.abs(var).max():
        raise EvaluationError("covariance is not non-negative")
    pos = var > 0.0
    sd = np.sqrt(np.where(pos, var, 1.0))
    x90 = np.where(pos, LAMBDA90 * sd, 0.0)
    # d(L sqrt y) = L dy / (2 sqrt y); a zero variance (no response) has no derivative
    jac = np.where(pos[:, None, :], (0.5 * LAMBDA90) * dvar / sd[:, None, :], 0.0)
    return x90, jac.transpose(0, 2, 1)


def x90_sensitivity(plant: Plant | RobustPlant, method: str, weights: Weights, *,
                    design: Design | None = None, wk: bool = True) -> X90Sensitivity:
    """x90 of every response and their exact derivatives along the ten ``log10`` weights.

    Parameters
    ----------
    plant : Plant or RobustPlant
        A nominal plant, or every condition of a robust scenario (the design is made on
        its nominal plant and measured on every condition).
    method : {"cm", "adm"}
        The design.
    weights : Weights
        The design weights (Table 5 names, dimensionless).
    design : Design, optional
        The design of ``method`` and ``weights`` on the (nominal) plant, if already made.
    wk : bool
        Differentiate the Wk-weighted accelerations too (default); without, their
        Jacobian rows are NaN and the call costs about half.

    Returns
    -------
    X90Sensitivity
        Values and Jacobians, for every condition (one on a nominal plant). With
        ``w_i = 10^x_i`` the Jacobian is ``d x90 / d x_i`` [SI unit per decade]; a weight
        that the method ignores (the accelerations in cm) has a zero column.

    Raises
    ------
    DesignError
        No design exists at ``weights``.
    EvaluationError
        A closed loop is unstable, or its eigenvectors are too ill-conditioned for the
        modal computation (where the evaluation itself falls back to Bartels-Stewart), or
        a covariance is not finite.
    """
    if isinstance(plant, RobustPlant):
        nominal, plants, names = plant.nominal, plant.plants, plant.names
    else:
        nominal, plants, names = plant, (plant,), ("nominal",)
    if method not in ("cm", "adm"):
        raise DesignError(f"x90_sensitivity: method cm or adm, not {method!r}")
    d = design if design is not None else make_design(nominal, method, weights)
    if d.problem is None:
        raise DesignError("the design has no weighted problem")
    dQ, dR, dN = weight_directions(nominal.car, method, weights, nominal.scenario.limits)
    V0_inv = _inverse(d.eigvecs, d.eigvecs_inv)
    dK = gain_sensitivity(d.problem, d.K, (d.eigvals, d.eigvecs), dQ, dR, dN,
                          eigvecs_inv=V0_inv)
    return _along(plants, names, d, dK, V0_inv, wk)


def x90_gain_sensitivity(plant: Plant | RobustPlant, design: Design,
                         directions: NDArray[np.float64], *, wk: bool = True
                         ) -> X90Sensitivity:
    """x90 of every response of ``u = -K x`` (``design.K``) and their exact derivatives
    along the gain directions ``directions`` (d, 2, 12) [N per state unit per unit of each
    direction's coordinate]: the covariance half of :func:`x90_sensitivity`, for a gain
    searched directly (no Riccati equation between the coordinates and the gain).

    Returns
    -------
    X90Sensitivity
        As :func:`x90_sensitivity`, the last axis of the Jacobian along ``directions``;
        ``gain_jacobian`` is ``directions``.

    Raises
    ------
    EvaluationError
        As :func:`x90_sensitivity`.
    """
    if isinstance(plant, RobustPlant):
        plants, names = plant.plants, plant.names
    else:
        plants, names = (plant,), ("nominal",)
    dK = np.asarray(directions, dtype=float)
    if dK.ndim != 3 or dK.shape[1:] != design.K.shape:
        raise EvaluationError(f"gain directions of shape {dK.shape}, not (d, "
                              f"{design.K.shape[0]}, {design.K.shape[1]})")
    return _along(plants, names, design, dK, _inverse(design.eigvecs, design.eigvecs_inv), wk)


def _along(plants: tuple[Plant, ...], names: tuple[str, ...], d: Design,
           dK: NDArray[np.float64], V0_inv: CArray, wk: bool) -> X90Sensitivity:
    """The covariance sensitivity of ``d``'s gain along ``dK`` on every plant of
    ``plants`` (the first the design's own)."""
    K = d.K
    s = _plant_stack(tuple(plants))
    if not d.eigvals.real.max() < 0:
        raise EvaluationError(f"condition {names[0]!r}: the closed loop is unstable")
    lam, V, V_inv = d.eigvals[None], d.eigvecs[None], V0_inv[None]
    if len(plants) > 1:
        lam_c, V_c = np.linalg.eig(s.A[1:] - s.B[1:] @ K)
        bad = np.flatnonzero(lam_c.real.max(axis=1) >= 0)
        if bad.size:
            raise EvaluationError(f"condition {names[1 + int(bad[0])]!r}: the closed loop "
                                  "is unstable")
        try:
            Vi_c = np.linalg.inv(V_c)
        except np.linalg.LinAlgError:
            raise EvaluationError("a condition's closed-loop eigenvectors are singular"
                                  ) from None
        if not np.abs(Vi_c).max() <= _COND_LIMIT:
            raise EvaluationError("a condition's closed-loop eigenvectors are too "
                                  "ill-conditioned for the modal sensitivity")
        lam = np.concatenate([lam, lam_c])
        V = np.concatenate([V, V_c])
        V_inv = np.concatenate([V_inv, Vi_c])
    with np.errstate(all="ignore"):  # non-finite results are refused in _x90
        var, dvar = _covariance_sensitivity(s, K, dK, lam, V, V_inv, wk=wk)
    rows = np.ones(len(VARIABLES), dtype=bool)
    if not wk:
        rows[s.rows_w] = False
    x90, jac = _x90(var, dvar, rows)
    return X90Sensitivity(tuple(names), x90, jac, K, dK)
