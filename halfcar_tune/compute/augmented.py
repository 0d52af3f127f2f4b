"""The closed loop's augmented state: plant, road shaping filter, rear-wheel delay and Wk filters.

State ``z = [x (12), r (1), d (order), wk1 (8), wk2 (8)]``: the plant of Eq. (2), the front
road height ``r = y1`` from the shaping filter ``r' = -a r + xi``, a Pade realisation of the
wheelbase delay ``y2 = e^{-s tau} y1``, and one ISO 2631-1 Wk filter per passenger
acceleration. The only input is the white noise ``xi`` of intensity ``W``
(:attr:`~halfcar_tune.model.road.RoadParams.noise_intensity`), so that the stationary
covariance ``X`` solves ``Acl X + X Acl' + W E E' = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.model.iso2631 import StateSpace, wk_filter
from halfcar_tune.model.responses import DESCRIPTIONS, UNITS, VARIABLES
from halfcar_tune.model.road import RoadParams
from halfcar_tune.model.vehicle import HalfCar

__all__ = ["DESCRIPTIONS", "UNITS", "VARIABLES", "Augmented", "ModalData", "build_augmented",
           "pade_delay", "plant_outputs"]


def pade_delay(tau: float, order: int) -> StateSpace:
    """Real modal state-space realisation of the ``(order, order)`` Pade approximant of
    ``e^{-s tau}``.

    With ``p = s tau`` the approximant is ``sum (-1)^k c_k p^k / sum c_k p^k`` with
    ``c_k = (2N-k)! N! / ((2N)! k! (N-k)!)``. It is realised from its partial fractions,
    ``D + sum_k r_k / (p - p_k)``, one real first-order or 2x2 block per pole: a companion
    form has eigenvectors whose condition number grows like 10^(1.3 N) (1e16 at N = 12),
    the modal form stays well conditioned to high order.
    """
    if order < 1:
        raise ValueError("Pade order must be at least 1")
    N = order
    c = np.array([
        math.factorial(2 * N - k) * math.factorial(N)
        / (math.factorial(2 * N) * math.factorial(k) * math.factorial(N - k))
        for k in range(N + 1)
    ])
    den = c[::-1]  # descending powers of p
    num = (c * (-1.0) ** np.arange(N + 1))[::-1]
    D = num[0] / den[0]
    rem = (num - D * den)[1:]  # strictly proper remainder, degree N-1
    poles = np.roots(den)
    dden = np.polyder(den)
    res = np.polyval(rem, poles) / np.polyval(dden, poles)
    A = np.zeros((N, N))
    B = np.zeros(N)
    C = np.zeros(N)
    i = 0
    for pk, rk in sorted(zip(poles, res, strict=True), key=lambda t: (t[0].imag, t[0].real)):
        if abs(pk.imag) < 1e-12 * abs(pk):
            A[i, i], B[i], C[i] = pk.real, 1.0, rk.real
            i += 1
        elif pk.imag > 0:
            # r/(p - s) + conj: states (Re, Im) of a complex mode
            sr, si = pk.real, pk.imag
            A[i:i + 2, i:i + 2] = [[sr, -si], [si, sr]]
            B[i:i + 2] = [1.0, 0.0]
            C[i:i + 2] = [2 * rk.real, -2 * rk.imag]
            i += 2
    if i != N:
        raise ValueError("Pade poles could not be paired")
    return StateSpace(A / tau, B / tau, C, float(D))


def plant_outputs(car: HalfCar) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Every response of :data:`VARIABLES` as ``Cx x + Dy [y1, y2]``, the one definition
    that the covariance, the frequency response and the simulation share.

    The force rows are zero (they are ``-K x`` and depend on the design) and so are the
    Wk-weighted rows (they come from the Wk filter's own states).

    Returns
    -------
    Cx : ndarray (16, 12)
        Rows over the plant state.
    Dy : ndarray (16, 2)
        Rows over the road heights at the two wheels.
    """
    p = car.params
    row = {name: i for i, name in enumerate(VARIABLES)}
    Cx = np.zeros((len(VARIABLES), car.A.shape[0]))
    Dy = np.zeros((len(VARIABLES), 2))
    for j, name in enumerate(("x", "theta", "xp1", "xp2", "xt1", "xt2")):
        Cx[row[name], j] = 1.0
    Cx[row["xp1_acc"]], Cx[row["xp2_acc"]] = car.passenger_acceleration_rows
    Cx[row["tyre1"], 4], Dy[row["tyre1"], 0] = 1.0, -1.0  # tyre deflection xt - y
    Cx[row["tyre2"], 5], Dy[row["tyre2"], 1] = 1.0, -1.0
    Cx[row["travel1"], [0, 1, 4]] = [1.0, p.b1, -1.0]  # (x + b1 theta) - xt1
    Cx[row["travel2"], [0, 1, 5]] = [1.0, -p.b2, -1.0]
    return Cx, Dy


@dataclass(frozen=True)
class ModalData:
    """Modal decompositions of the two design-independent blocks of the cascade.

    Subscript ``i`` is the input block (road filter and delay), ``w`` the two Wk filters.
    """

    lam_i: NDArray[np.complex128]
    e_i: NDArray[np.complex128]
    """Noise input in input-block modal coordinates."""
    X_ii: NDArray[np.complex128]
    """Modal covariance of the input block (independent of the design)."""
    G_pi: NDArray[np.complex128]
    """``A[plant, inputs] @ V_i``: road input to the plant from the input modes."""
    lam_w: NDArray[np.complex128]
    H_wp: NDArray[np.complex128]
    """``V_w^-1 @ A[wk, plant]``: plant to Wk-mode coupling."""
    C_i: NDArray[np.complex128]
    """``C[:, inputs] @ V_i``."""
    C_w: NDArray[np.complex128]
    """``C[:, wk] @ V_w``."""
    var_ii: NDArray[np.float64]
    """Output variances due to the input block alone, ``Re diag(C_i X_ii C_i^H)``."""
    # what every design uses of the above, precomputed for the inner loop
    M_ip: NDArray[np.complex128]
    """``W e_i E_p' + X_ii G_pi^H``: with ``Vp^-H`` on the right, the right-hand side of the
    input-plant block of the modal Lyapunov equation."""
    H_wp_H: NDArray[np.complex128]
    """``H_wp^H``."""
    neg_lam_i: NDArray[np.complex128]
    """``-lam_i``."""
    conj_lam_w: NDArray[np.complex128]
    """``conj(lam_w)``."""
    neg_D_iw: NDArray[np.complex128]
    """``-(lam_i + conj(lam_w)')``, the divisor of the input-Wk block."""
    C_p0: NDArray[np.float64]
    """``C[:, plant]`` with zero force rows (they become ``-K``)."""
    GE_p: NDArray[np.complex128]
    """``[G_pi, E[plant]]``: ``Vp^-1 GE_p`` is the road input from the input modes and the
    noise input, in plant modal coordinates."""
    rows_i: NDArray[np.intp] | slice
    """The outputs that read the input block (the tyre deflections: ``C_i`` is zero
    elsewhere), a slice when consecutive."""
    C_i_rows: NDArray[np.complex128]
    """``C_i[rows_i]``."""
    rows_w: NDArray[np.intp] | slice
    """The outputs that read the Wk block (the weighted accelerations), which read nothing
    else: so their variance is ``diag(C_w X_ww C_w^H)`` alone (a slice when consecutive)."""
    HG_w: NDArray[np.complex128]
    """``H_wp' G_r`` side by side over ``r`` in ``rows_w``, ``G_r = c_r' conj(c_r) / -(lam_w
    + conj(lam_w)')`` with ``c_r = C_w[r]``: with ``X_ww = (T + T^H) / -(lam_w + conj
    (lam_w)')`` and ``T = H_wp Vp X_pw``, ``c_r X_ww c_r^H = 2 Re sum((Vp' HG_r) * X_pw)``."""


def _as_slice(rows: NDArray[np.intp]) -> NDArray[np.intp] | slice:
    """``rows`` as a slice if they are consecutive (cheaper to index)."""
    if rows.size and np.array_equal(rows, np.arange(rows[0], rows[0] + rows.size)):
        return slice(int(rows[0]), int(rows[0]) + rows.size)
    return rows


def _modal_data(A: NDArray[np.float64], E: NDArray[np.float64], C: NDArray[np.float64],
                W: float, ip: slice, ii: slice, iw: slice) -> ModalData:
    lam_i, Vi = np.linalg.eig(A[ii, ii])
    lam_w, Vw = np.linalg.eig(A[iw, iw])
    e_i = np.linalg.solve(Vi, E[ii])
    X_ii = -W * np.outer(e_i, e_i.conj()) / (lam_i[:, None] + lam_i.conj()[None, :])
    C_i = C[:, ii] @ Vi
    G_pi = A[ip, ii] @ Vi
    H_wp = np.linalg.solve(Vw, A[iw, ip])
    C_w = C[:, iw] @ Vw
    C_p0 = np.ascontiguousarray(C[:, ip])
    rows_i = np.flatnonzero(np.any(C[:, ii] != 0, axis=1))
    rows_w = np.flatnonzero(np.any(C[:, iw] != 0, axis=1))
    if np.any(C[np.ix_(rows_w, np.r_[ip, ii])] != 0):  # not a cascade output: programming error
        raise ValueError("an output reads the Wk filters and another block")
    neg_D_ww = -(lam_w[:, None] + lam_w.conj()[None, :])
    return ModalData(
        lam_i=lam_i, e_i=e_i, X_ii=X_ii, G_pi=G_pi, lam_w=lam_w,
        H_wp=H_wp, C_i=C_i, C_w=C_w,
        var_ii=np.real(np.sum((C_i @ X_ii) * C_i.conj(), axis=1)),
        M_ip=W * np.outer(e_i, E[ip]) + X_ii @ G_pi.conj().T,
        H_wp_H=np.ascontiguousarray(H_wp.conj().T),
        neg_lam_i=-lam_i, conj_lam_w=lam_w.conj(),
        neg_D_iw=-(lam_i[:, None] + lam_w.conj()[None, :]),
        C_p0=C_p0, GE_p=np.column_stack([G_pi, E[ip]]),
        rows_i=_as_slice(rows_i), C_i_rows=C_i[rows_i], rows_w=_as_slice(rows_w),
        HG_w=np.concatenate([H_wp.T @ (np.outer(C_w[r], C_w[r].conj()) / neg_D_ww)
                             for r in rows_w], axis=1),
    )


@dataclass(frozen=True)
class Augmented:
    """Open-loop augmented system; closing the loop replaces the plant block with ``A - B K``."""

    A: NDArray[np.float64]
    """Augmented state matrix with the plant open loop."""
    B: NDArray[np.float64]
    """Actuator input, (nz, 2)."""
    E: NDArray[np.float64]
    """White-noise input, (nz,)."""
    W: float
    """Noise intensity [m^2/s]."""
    C: NDArray[np.float64]
    """Output rows over z, one per :data:`VARIABLES`; force rows are zero (added as -K)."""
    force_rows: tuple[int, int]
    """Indices of ``f1, f2`` in :data:`VARIABLES`."""
    n_plant: int
    """Number of plant states (12)."""
    blocks: dict[str, slice]
    """Where each part of ``z`` lives."""
    tau: float
    """Wheelbase delay [s]."""
    road: RoadParams
    """The road driving it (after any calibration)."""
    modal: ModalData
    """Design-independent parts of the modal covariance computation."""

    def output_matrix(self, K: NDArray[np.float64]) -> NDArray[np.float64]:
        """Output rows over z for ``u = -K x`` (the force rows become ``-K``)."""
        C = self.C.copy()
        C[list(self.force_rows), : self.n_plant] = -K
        return C

    def closed_loop(
        self, K: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(Acl, C)`` for ``u = -K x``."""
        Acl = self.A.copy()
        Acl[:, : self.n_plant] -= self.B @ K
        return Acl, self.output_matrix(K)


def build_augmented(car: HalfCar, road: RoadParams, *, pade_order: int = 10) -> Augmented:
    """Assemble the augmented system for a vehicle on a road.

    Parameters
    ----------
    car : HalfCar
        Plant matrices.
    road : RoadParams
        Road spectrum and speed.
    pade_order : int
        Order of the Pade approximation of the rear-wheel delay.
    """
    tau = road.delay(car.params.wheelbase)
    pd = pade_delay(tau, pade_order)
    wk = wk_filter()
    a = road.pole
    n, nd, nw = car.A.shape[0], pade_order, wk.A.shape[0]
    ix = slice(0, n)
    ir = n
    idl = slice(n + 1, n + 1 + nd)
    iw1 = slice(n + 1 + nd, n + 1 + nd + nw)
    iw2 = slice(n + 1 + nd + nw, n + 1 + nd + 2 * nw)
    nz = n + 1 + nd + 2 * nw
    g1, g2, g3, g4 = (car.G[:, j] for j in range(4))
    A = np.zeros((nz, nz))
    A[ix, ix] = car.A
    # y1 = r, y1' = -a r + xi, y2 = Cd d + Dd r, y2' = Cd (Ad d + Bd r) + Dd (-a r + xi)
    A[ix, ir] = g1 + g2 * pd.D - a * g3 + g4 * (pd.C @ pd.B - a * pd.D)
    A[ix, idl] = np.outer(g2, pd.C) + np.outer(g4, pd.C @ pd.A)
    A[ir, ir] = -a
    A[idl, ir] = pd.B
    A[idl, idl] = pd.A
    V = car.passenger_acceleration_rows
    for blk, v in ((iw1, V[0]), (iw2, V[1])):
        A[blk, blk] = wk.A
        A[blk, ix] = np.outer(wk.B, v)
    B = np.zeros((nz, 2))
    B[ix] = car.B
    E = np.zeros(nz)
    E[ix] = g3 + g4 * pd.D
    E[ir] = 1.0
    Cx, Dy = plant_outputs(car)
    C = np.zeros((len(VARIABLES), nz))
    row = {name: i for i, name in enumerate(VARIABLES)}
    C[:, ix] = Cx
    C[:, ir] += Dy[:, 0] + pd.D * Dy[:, 1]  # y1 = r, y2 = Cd d + Dd r
    C[:, idl] += np.outer(Dy[:, 1], pd.C)
    C[row["xp1_acc_wk"], iw1] = wk.C
    C[row["xp2_acc_wk"], iw2] = wk.C
    inputs, wks = slice(ir, idl.stop), slice(iw1.start, iw2.stop)
    modal = _modal_data(A, E, C, road.noise_intensity, ix, inputs, wks)
    if {row["f1"], row["f2"]} & set(np.arange(len(VARIABLES))[modal.rows_w].tolist()):
        raise ValueError("a force row reads the Wk filters")
    return Augmented(
        A=A, B=B, E=E, W=road.noise_intensity, C=C,
        force_rows=(row["f1"], row["f2"]), n_plant=n,
        blocks={"plant": ix, "road": slice(ir, ir + 1), "delay": idl, "wk1": iw1, "wk2": iw2,
                "inputs": inputs, "wk": wks},
        tau=tau, road=road, modal=modal,
    )
