"""The exact statistics of a sampled controller's loop: the closed loop of truth and
controller, its stationary covariance (by blocks for the plain LQG controller, whose
estimation error separates, or the whole loop's discrete Lyapunov equation) and the x90 of
every response at the sample instants. The design is :mod:`halfcar_tune.compute.lqg`'s; its
docstring states the assumptions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import LAMBDA90
from halfcar_tune.compute.lqg import LqgController, _dlyap_doubling, _filter
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.errors import EvaluationError, ParameterError

__all__ = ["LqgEvaluation", "closed_loop", "evaluate_lqg"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LqgEvaluation:
    """x90 of every response of the sampled loop, at the sample instants."""

    controller: LqgController
    x90: dict[str, float]
    """Keyed by :data:`~halfcar_tune.compute.augmented.VARIABLES` [SI]; NaN for the Wk rows
    of a sampled plant without the Wk filters."""
    spectral_radius: float
    """Largest ``|eigenvalue|`` of the closed loop (< 1)."""
    Acl: Array
    """Closed-loop matrix over ``[z, xc]``."""
    Qcl: Array
    """Covariance of its noise input per sample."""
    X: Array
    """Stationary covariance over ``[z, xc]``."""


def closed_loop(sp: SampledPlant, ctrl: LqgController
                ) -> tuple[Array, Array, Array, Array]:
    """``(Acl, Qcl, Ra, Va)`` of the loop over ``[z, xc]``: ``zeta[k+1] = Acl zeta[k] +
    noise`` with noise covariance ``Qcl``, and the command acting over the sample, ``a[k] =
    Ra zeta[k] + Va v[k]`` (``v`` the sensor noise)."""
    nz = sp.Phi.shape[0]
    nc = ctrl.A.shape[0]
    ny = sp.Cy.shape[0]
    Dh = sp.Dy @ ctrl.held_row  # (ny, nc)
    Yz, Yc = sp.Cy, Dh  # y = Yz z + Yc xc + v
    Uz, Uc = ctrl.D @ Yz, ctrl.C + ctrl.D @ Yc
    if sp.delay_samples == 0:
        Ra = np.hstack([Uz, Uc])
        Va = ctrl.D
    else:
        Ra = np.hstack([np.zeros((2, nz)), ctrl.apply_row])
        Va = np.zeros((2, ny))
    Acl = np.zeros((nz + nc, nz + nc))
    Acl[:nz, :nz] = sp.Phi
    Acl[:nz] += sp.Gam @ Ra
    Acl[nz:, :nz] = ctrl.B @ Yz
    Acl[nz:, nz:] = ctrl.A + ctrl.B @ Yc
    Gv = np.vstack([sp.Gam @ Va, ctrl.B])
    Qcl = (Gv * sp.Rv) @ Gv.T
    Qcl[:nz, :nz] += sp.Qw
    return Acl, 0.5 * (Qcl + Qcl.T), Ra, Va


def _structure(sp: SampledPlant, nc: int) -> _Structure:
    """The change of coordinates ``eta = T zeta`` and the weight-independent error block
    (cached per sampled plant and controller size)."""
    key = (id(sp), nc)
    hit = _STRUCTURES.get(key)
    if hit is not None and hit[0] is sp:
        return hit[1]
    nz = sp.Phi.shape[0]
    i_s = sp.i_s
    ns = i_s.size
    i_w = np.setdiff1d(np.arange(nz), i_s)
    n = nz + nc
    Tinv = np.zeros((n, n))  # zeta = Tinv eta, eta = [xc, z_w, e]
    Tinv[nz + np.arange(nc), np.arange(nc)] = 1.0          # xc = R
    Tinv[i_s, np.arange(ns)] = 1.0                          # z_s = s_hat + e
    Tinv[i_w, nc + np.arange(i_w.size)] = 1.0               # z_w = W
    Tinv[i_s, nc + i_w.size + np.arange(ns)] = 1.0
    T = np.linalg.inv(Tinv)
    if i_w.size:
        lam_w, V_w = np.linalg.eig(sp.Phi[np.ix_(i_w, i_w)])
        V_w_inv = np.linalg.inv(V_w)
    else:
        lam_w = V_w = V_w_inv = np.zeros((0, 0), dtype=complex)
    st = _Structure(T=T, Tinv=Tinv, nc=nc, nw=i_w.size, ns=ns, lam_w=lam_w.ravel(), V_w=V_w,
                    V_w_inv=V_w_inv)
    if len(_STRUCTURES) > 32:
        _STRUCTURES.clear()
    _STRUCTURES[key] = (sp, st)
    return st


@dataclass(frozen=True, eq=False)
class _Structure:
    T: Array
    Tinv: Array
    nc: int
    nw: int
    ns: int
    lam_w: NDArray[np.complex128]
    """Eigenvalues of the Wk filters' block (weight-independent), with its eigenvectors."""
    V_w: NDArray[np.complex128]
    V_w_inv: NDArray[np.complex128]
    X_ee: list[Array] = field(default_factory=list)
    """The error covariance once computed (a one-element list: the cache)."""


_STRUCTURES: dict[tuple[int, int], tuple[SampledPlant, _Structure]] = {}


def _stein_left_modal(lam: NDArray[np.complex128], V: NDArray[np.complex128],
                      V_inv: NDArray[np.complex128], B: Array, C: Array) -> Array:
    """``X = A X B' + C`` with ``A = V diag(lam) V^-1``: the rows of ``Y = V^-1 X`` solve
    ``(I - lam_i B) y_i' = (V^-1 C)_i'`` (one batched LU)."""
    Ct = V_inv @ C
    m = B.shape[0]
    Ms = np.eye(m)[None, :, :] - lam[:, None, None] * B[None, :, :]
    Y = np.linalg.solve(Ms, Ct[:, :, None])[:, :, 0]
    return np.asarray((V @ Y).real)


def _dlyap(A: Array, Q: Array) -> Array:
    with np.errstate(all="ignore"):
        X = _dlyap_doubling(A, Q)
    if X is None:
        try:
            X = sla.solve_discrete_lyapunov(A, Q)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise EvaluationError(f"the sampled covariance equation failed: {exc}") from None
    return np.asarray(0.5 * (X + X.T))


def _structured_covariance(sp: SampledPlant, Acl: Array, Qcl: Array, nc: int) -> Array:
    """The stationary covariance of the loop by blocks (the separation principle).

    In the coordinates ``eta = [R, W, E]`` (``R = xc = [s[k|k-1], commands]``, ``W`` the
    truth states outside the design model, the Wk filters, and ``E = s - s[k|k-1]`` the
    a-priori estimation error) the closed loop is block triangular::

        R+ = A_RR R + A_RE E + n_R,   W+ = A_WR R + A_WW W + A_WE E + n_W,   E+ = A_EE E + n_E

    with ``A_EE = Phi (I - M Cy)`` and the noise of ``E``, ``w - Phi M v``, independent of the
    weights: its covariance ``X_EE`` (the filter's a-priori error covariance) is computed once
    per sampled plant. The steady-state filter is the optimal one for the truth's design
    part (same model, same noise), so the error is orthogonal to every past measurement and
    hence to ``R`` (``X_RE = 0``, the separation principle), and ``R`` is driven by the
    innovations alone: ``X_RR = A_RR X_RR A_RR' + A_RE X_EE A_RE' + Q_RR`` (doubling on the
    regulator block, 25 to 29 states instead of the loop's 50 to 70). ``X_WE``, ``X_WR`` and
    ``X_WW`` solve Stein equations whose left factor is the Wk filters' fixed block,
    diagonalised once (:func:`_stein_left_modal`). Returns the covariance over ``zeta = [z,
    xc]`` (``Tinv X_eta Tinv'``).
    """
    st = _structure(sp, nc)
    A = st.T @ Acl @ st.Tinv
    Q = st.T @ Qcl @ st.T.T
    R = slice(0, nc)
    W = slice(nc, nc + st.nw)
    E = slice(nc + st.nw, nc + st.nw + st.ns)
    if not st.X_ee:
        st.X_ee.append(_dlyap(A[E, E], Q[E, E]))
    X_ee = st.X_ee[0]
    A_RR, A_RE = A[R, R], A[R, E]
    X_rr = _dlyap(A_RR, A_RE @ X_ee @ A_RE.T + Q[R, R])
    X = np.zeros_like(A)
    X[R, R] = X_rr
    X[E, E] = X_ee
    if st.nw:
        A_WR, A_WW, A_WE, A_EE = A[W, R], A[W, W], A[W, E], A[E, E]
        args = (st.lam_w, st.V_w, st.V_w_inv)
        # X_WE = A_WW X_WE A_EE' + (A_WR X_RE + A_WE X_EE) A_EE' + Q_WE, X_RE = 0
        X_we = _stein_left_modal(*args, A_EE, A_WE @ X_ee @ A_EE.T + Q[W, E])
        # X_WR = A_WW X_WR A_RR' + (A_WR X_RR + A_WE X_ER) A_RR' + (A_WW X_WE + A_WE X_EE
        #        + A_WR X_RE) A_RE' + Q_WR
        X_wr = _stein_left_modal(*args, A_RR, A_WR @ X_rr @ A_RR.T
                                 + (A_WW @ X_we + A_WE @ X_ee) @ A_RE.T + Q[W, R])
        # X_WW = A_WW X_WW A_WW' + the rest of (A X A')_WW + Q_WW
        H = A_WW @ (X_wr @ A_WR.T + X_we @ A_WE.T)
        C_ww = A_WR @ X_rr @ A_WR.T + A_WE @ X_ee @ A_WE.T + H + H.T + Q[W, W]
        lam = st.lam_w
        Y = (st.V_w_inv @ C_ww @ st.V_w_inv.T) / (1.0 - lam[:, None] * lam[None, :])
        X_ww = (st.V_w @ Y @ st.V_w.T).real
        X[W, W] = 0.5 * (X_ww + X_ww.T)
        X[W, E], X[E, W] = X_we, X_we.T
        X[W, R], X[R, W] = X_wr, X_wr.T
    return st.Tinv @ X @ st.Tinv.T


def evaluate_lqg(sp: SampledPlant, ctrl: LqgController, *,
                 method: Literal["structured", "full"] = "structured") -> LqgEvaluation:
    """x90 of every response of the sampled loop at the sample instants.

    ``method``: ``structured`` (default) solves the covariance by blocks, the estimation
    error's once per sampled plant (:func:`_structured_covariance`); ``full`` solves the
    discrete Lyapunov equation of the whole loop (the reference it is tested against, to
    1e-9). ``structured`` needs the controller's filter to be :func:`kalman_filter`'s
    (every :func:`lqg_design` controller); a controller that is not ``plain`` is solved
    ``full`` whatever ``method`` says.

    Raises
    ------
    EvaluationError
        The sampled loop is unstable (the message gives its spectral radius) or its
        covariance is not finite.
    """
    Acl, Qcl, Ra, Va = closed_loop(sp, ctrl)
    if ctrl.plain:
        # separation: the loop's eigenvalues are the regulator's, the filter error's and the
        # truth's uncontrolled parts' (road, delay, Wk), plus zeros (the command buffer)
        ir = sp.i_s if ctrl.K.shape[1] == sp.i_s.size else sp.i_x
        reg = sp.Phi[np.ix_(ir, ir)] - sp.Gam[ir] @ ctrl.K
        radius = max(float(np.abs(np.linalg.eigvals(reg)).max()), _filter(sp).radius)
    else:  # no separation: the whole loop's, and its covariance from the whole loop
        radius = float(np.abs(np.linalg.eigvals(Acl)).max())
        method = "full"
    if not radius < 1.0:
        raise EvaluationError(f"the sampled loop is unstable (spectral radius {radius:.4g} at "
                              f"{1 / sp.sample_time:g} Hz, {sp.delay_samples} samples of "
                              "delay)")
    if method == "structured":
        X = _structured_covariance(sp, Acl, Qcl, ctrl.A.shape[0])
    elif method == "full":
        X = _dlyap(Acl, Qcl)
    else:
        raise ParameterError(f"unknown method {method!r} (known: structured, full)")
    nz = sp.Phi.shape[0]
    out = np.zeros((len(VARIABLES), Acl.shape[0]))
    out[:, :nz] = np.nan_to_num(sp.out, nan=0.0)
    var = np.einsum("ij,jk,ik->i", out, X, out)
    if sp.force_is_command:
        for r, row in enumerate(sp.plant.aug.force_rows):
            var[row] = Ra[r] @ X @ Ra[r] + float((Va[r] * sp.Rv) @ Va[r])
    if not np.all(np.isfinite(var)) or var.min() < -1e-9 * np.abs(var).max():
        raise EvaluationError("the sampled covariance is not finite and non-negative")
    x90 = {v: LAMBDA90 * math.sqrt(max(float(s2), 0.0)) for v, s2 in zip(VARIABLES, var,
                                                                         strict=True)}
    if not sp.wk:
        x90["xp1_acc_wk"] = x90["xp2_acc_wk"] = math.nan
    return LqgEvaluation(ctrl, x90, radius, Acl, Qcl, X)
