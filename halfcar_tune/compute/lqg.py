"""The sampled LQG controller of a design, and the exact statistics of the loop that runs.

**Regulator.** The weights keep their meaning: the design's continuous problem
(:class:`~halfcar_tune.compute.riccati.LqrProblem`, ``int x'Qx + 2x'Nu + u'Ru dt`` on the 12
plant states) is sampled exactly over one interval with the command held
(:func:`~halfcar_tune.compute.sampled.sampled_cost`, Van Loan) and solved as a discrete
Riccati equation with the cross term. With an actuator lag the regulated state is the plant
and the two actuator forces, which get no weight of their own; ``R`` then weighs the command
(equal to the force at low frequency), ``N`` couples the state with the command.

**Delay.** With ``d`` samples of computation delay the gain acts on the *predicted* state,
``u[k] = -K E[x[k+d] | y[0..k]]``: for a discrete system with an input delay this is the
optimal stochastic control of the same cost (certainty equivalence; the prediction runs the
design model ``d`` steps forward from the filtered state with the commands already sent),
so the gain is the delay-free one and the weights mean what they meant. (Extending the
design model with the delay states would give the same gain on a larger Riccati equation.)

**Filter.** A steady-state discrete Kalman filter of the design model (plant, road filter,
Pade delay, actuator lag) with the road's real process noise (Van Loan) and the sensors'
noise, in the current-estimator form: ``s[k|k] = s[k|k-1] + M (y[k] - Cy s[k|k-1] - Dy
h[k])``, ``s[k+1|k] = Phi s[k|k] + Gam a[k]``, with ``a`` the command acting over the sample
and ``h`` the force at the sample (the previous one). The filter does not depend on the
weights and is computed once per sampled plant.

**Controller.** ``xc = [s[k|k-1], u[k-1], ..., u[k-L]]`` (the commands sent and not yet acting,
``L = d``, one more when a sensor sees the held force directly), ``xc[k+1] = A xc[k] + B y[k]``,
``u[k] = C xc[k] + D y[k]``; ``u[k]`` is the command that acts over ``[t_{k+d}, t_{k+d+1})``.

**Statistics** (:mod:`halfcar_tune.compute.lqg_statistics`). The closed loop of truth
``z`` (with the Wk filters) and controller is a linear recursion driven by the sampled road
noise and the sensor noise; its stationary covariance solves the discrete Lyapunov equation
``X = Acl X Acl' + Qcl`` (squared doubling, ``X = sum Acl^k Qcl Acl'^k``). The x90 are **at
the sample instants** (the standard for a sampled loop; between the samples the variance
differs by O(T)); the force of an ideal actuator is the held command, the same all the
interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from halfcar_tune.compute.design import Design
from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.compute.riccati import LqrProblem
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.errors import DesignError, EvaluationError, ParameterError

__all__ = ["LqgController", "check_sample_rate", "controller_of_gain", "discrete_lqr",
           "kalman_filter", "lqg_design"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LqgController:
    """``xc[k+1] = A xc[k] + B y[k]``, ``u[k] = C xc[k] + D y[k]``: sensors in, commands out.

    ``u[k]`` [N] is the force command for the interval that starts ``delay_samples`` samples
    after the instant ``k`` the sensors were read.
    """

    A: Array
    B: Array
    C: Array
    D: Array
    sample_time: float
    """[s]."""
    delay_samples: int
    inputs: tuple[str, ...]
    input_units: tuple[str, ...]
    outputs: tuple[str, ...] = ("f1", "f2")
    output_units: tuple[str, ...] = ("N", "N")
    K: Array = field(default_factory=lambda: np.zeros((2, 0)))
    """Regulator gain over the regulated state (plant, then actuator forces), or over the
    whole design state (:func:`controller_of_gain`)."""
    buffer: int = 0
    """``L``: commands kept in the state (the last ``2 L`` entries of ``xc``)."""
    apply_row: Array = field(default_factory=lambda: np.zeros((2, 0)))
    """The command acting now as rows over ``xc`` (with a delay), empty without one."""
    held_row: Array = field(default_factory=lambda: np.zeros((2, 0)))
    """The force acting at the sample as rows over ``xc`` (used by ``Dy``)."""
    command_input: Array = field(default_factory=lambda: np.zeros((0, 2)))
    """``G`` (nc, 2): where the controller's own command enters its state, ``A = A0 + G C``,
    ``B = B0 + G D`` (its command buffer, and with no delay its one-step prediction). The
    law that runs on the car (:mod:`halfcar_tune.compute.controller_law`) feeds the state
    the command actually applied, clipped at the actuator's maximum, through ``G``."""
    plain: bool = True
    """The controller is :func:`lqg_design`'s on the true noise model: its filter is the
    optimal one, so the loop separates into regulator and filter error. False for the
    robust structure of :mod:`halfcar_tune.compute.robust_lqg` (recovered filter, washout):
    its statistics come from the whole loop."""

    def simulate(self, y: Array, xc0: Array | None = None) -> Array:
        """The commands ``u[k]`` (N, 2) for the sensor samples ``y`` (N, ny), from ``xc0``
        (zero by default)."""
        xc = np.zeros(self.A.shape[0]) if xc0 is None else np.array(xc0, dtype=float)
        u = np.empty((y.shape[0], self.C.shape[0]))
        for k, yk in enumerate(np.asarray(y, dtype=float)):
            u[k] = self.C @ xc + self.D @ yk
            xc = self.A @ xc + self.B @ yk
        return u


def check_sample_rate(plant: Plant, sample_rate: float, method: str = "adm") -> float:
    """Refuse a rate below twice the highest closed-loop frequency ``max |lambda| / 2 pi``
    of the continuous state-feedback loop of the scenario's own (Table 5) design; return
    that frequency [Hz].

    Raises
    ------
    ParameterError
        ``sample_rate`` [Hz] is too low; the message gives both numbers.
    """
    from halfcar_tune.compute.evaluate import make_design

    d = make_design(plant, method)
    f_max = float(np.abs(d.eigvals).max()) / (2 * math.pi)
    if sample_rate < 2 * f_max:
        raise ParameterError(f"sensors.sample_rate {sample_rate:g} Hz is below twice the "
                             f"highest closed-loop frequency of the {method} Table 5 design, "
                             f"2 x {f_max:.4g} Hz = {2 * f_max:.4g} Hz")
    return f_max


# ----------------------------------------------------------------------------- Riccati


def _dare_symplectic(A: Array, B: Array, Q: Array, R: Array, N: Array) -> Array | None:
    """Stabilising solution of ``P = Q + A'PA - (A'PB + N)(R + B'PB)^-1 (B'PA + N')`` from
    the stable eigenvectors of the symplectic matrix, on balanced states; None when it fails
    its residual check (the caller uses scipy)."""
    n = A.shape[0]
    try:
        Rinv = np.linalg.inv(R)
        _, (t, _) = sla.matrix_balance(A, permute=False, separate=True)
        As = A / t[:, None] * t[None, :]
        Bs = B / t[:, None]
        Qs = Q * t[:, None] * t[None, :]
        Ns = N * t[:, None]
        Ah = As - Bs @ Rinv @ Ns.T
        Qh = Qs - Ns @ Rinv @ Ns.T
        G = Bs @ Rinv @ Bs.T
        AiT = np.linalg.inv(Ah).T
        Z = np.block([[Ah + G @ AiT @ Qh, -G @ AiT], [-AiT @ Qh, AiT]])
        lam, V = np.linalg.eig(Z)
    except (np.linalg.LinAlgError, ValueError):
        return None
    stable = np.flatnonzero(np.abs(lam) < 1.0)
    if stable.size != n:
        return None
    U = V[:, stable]
    try:
        Ps = np.linalg.solve(U[:n].T, U[n:].T).T
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(Ps)) or np.abs(Ps.imag).max() > 1e-8 * np.abs(Ps).max():
        return None
    Ps = 0.5 * (Ps.real + Ps.real.T)
    P = Ps / t[:, None] / t[None, :]
    if _dare_residual(A, B, Q, R, N, P) > 1e-9:
        return None
    return np.asarray(P)


def _dare_residual(A: Array, B: Array, Q: Array, R: Array, N: Array, P: Array) -> float:
    APB = A.T @ P @ B + N
    res = Q + A.T @ P @ A - P - APB @ np.linalg.solve(R + B.T @ P @ B, APB.T)
    return float(np.linalg.norm(res)) / max(float(np.linalg.norm(P)), 1e-300)


_COST_MAPS: dict[int, tuple[SampledPlant, Array]] = {}


def _cost_map(sp: SampledPlant) -> Array:
    """The linear map ``vec Mc -> vec Md``, ``Md = sum_j w_j Phit_j' Mc Phit_j`` (cached per
    sampled plant: one matrix-vector product per design instead of the quadrature)."""
    hit = _COST_MAPS.get(id(sp))
    if hit is not None and hit[0] is sp:
        return hit[1]
    Ph = sp.cost_Phit
    N = Ph.shape[1]
    # Md[a, d] = sum_j w_j sum_bc Ph[j, b, a] Mc[b, c] Ph[j, c, d]
    K = np.einsum("j,jba,jcd->adbc", sp.cost_w, Ph, Ph).reshape(N * N, N * N)
    if len(_COST_MAPS) > 32:
        _COST_MAPS.clear()
    _COST_MAPS[id(sp)] = (sp, K)
    return K


def discrete_lqr(sp: SampledPlant, problem: LqrProblem) -> Array:
    """The discrete gain ``K`` (2, nx) of the sampled problem, ``u[k] = -K x[k]``.

    The continuous cost on the plant, ``[x; u]' [[Q, N], [N', R]] [x; u]``, is extended with
    zero weight on the actuator forces (with a lag), sampled exactly over ``T`` with ``u``
    held (:func:`~halfcar_tune.compute.sampled.cost_quadrature`) into ``[[Qd, Nd], [Nd',
    Rd]]``, and ``K = (Rd + Gam'P Gam)^-1 (Gam'P Phi + Nd')`` with ``P`` the stabilising
    solution of the discrete Riccati equation (symplectic eigenvectors, else
    :func:`scipy.linalg.solve_discrete_are`).

    Raises
    ------
    DesignError
        No stabilising solution.
    """
    nx = sp.i_x.size
    Mc = np.zeros((nx + 2, nx + 2))
    Mc[:12, :12] = problem.Q
    Mc[:12, nx:] = problem.N
    Mc[nx:, :12] = problem.N.T
    Mc[nx:, nx:] = problem.R
    Md = _cost_map(sp) @ Mc.ravel()
    Md = Md.reshape(nx + 2, nx + 2)
    Md = 0.5 * (Md + Md.T)
    Qd, Nd, Rd = Md[:nx, :nx], Md[:nx, nx:], Md[nx:, nx:]
    Phi = sp.Phi[np.ix_(sp.i_x, sp.i_x)]
    Gam = sp.Gam[sp.i_x]
    P = _dare_symplectic(Phi, Gam, Qd, Rd, Nd)
    if P is None:
        try:
            P = sla.solve_discrete_are(Phi, Gam, Qd, Rd, s=Nd)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"the sampled Riccati equation has no stabilising solution: "
                              f"{exc}") from None
    K = np.linalg.solve(Rd + Gam.T @ P @ Gam, Gam.T @ P @ Phi + Nd.T)
    if not np.all(np.isfinite(K)):
        raise DesignError("the sampled Riccati solution is not finite")
    return np.asarray(K)


# ----------------------------------------------------------------------------- filter


@dataclass(frozen=True)
class _Filter:
    M: Array
    """Filtered-form gain, (ns, ny)."""
    P: Array
    """A-priori error covariance (ns, ns)."""
    radius: float
    """Spectral radius of the error dynamics and of the truth's uncontrolled parts."""


_FILTERS: dict[int, tuple[SampledPlant, _Filter]] = {}


def kalman_filter(sp: SampledPlant) -> tuple[Array, Array]:
    """``(M, P)``: the steady-state Kalman gain of the filtered estimate and the a-priori
    error covariance of the design model (cached per sampled plant).

    ``P = Phi P Phi' - Phi P Cy' (Cy P Cy' + Rv)^-1 Cy P Phi' + Qw``, ``M = P Cy' (Cy P Cy' +
    Rv)^-1`` (:func:`scipy.linalg.solve_discrete_are` on the dual problem).

    Raises
    ------
    EvaluationError
        The filter's Riccati equation has no stabilising solution (an unobservable unstable
        mode).
    """
    f = _filter(sp)
    return f.M, f.P


def _filter(sp: SampledPlant) -> _Filter:
    hit = _FILTERS.get(id(sp))
    if hit is not None and hit[0] is sp:
        return hit[1]
    i = sp.i_s
    Phi = sp.Phi[np.ix_(i, i)]
    Q = sp.Qw[np.ix_(i, i)]
    C = sp.Cy[:, i]
    R = np.diag(sp.Rv)
    try:
        P = sla.solve_discrete_are(Phi.T, C.T, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise EvaluationError(f"the Kalman filter's Riccati equation failed: {exc}") from None
    P = 0.5 * (P + P.T)
    M = np.linalg.solve(C @ P @ C.T + R, C @ P).T
    # Hewer's iteration (Newton on the Riccati equation): the error covariance of the gain
    # M, then the optimal gain of that covariance. The states span metres to m/s^2 and
    # scipy's solution is off by up to 0.6 % of the error's standard deviations on
    # paper-sensors; two or three steps make the filter optimal to rounding, which the
    # structured covariance of :func:`evaluate_lqg` relies on (the error orthogonal to the
    # estimate).
    # A step is kept only while it converges (the change shrinks and the error dynamics stay
    # stable): with nearly noiseless sensors the equation is too ill-conditioned for it.
    eye = np.eye(i.size)
    last = math.inf
    for _ in range(8):
        err = Phi @ (eye - M @ C)
        PhiM = Phi @ M
        with np.errstate(all="ignore"):
            P_new = _dlyap_doubling(err, Q + (PhiM * sp.Rv) @ PhiM.T)
        if P_new is None or not np.all(np.isfinite(P_new)):
            break
        P_new = 0.5 * (P_new + P_new.T)
        d = np.sqrt(np.abs(np.diag(P_new)))
        d = np.maximum(d, 1e-300 + 1e-30 * float(d.max()))
        change = float((np.abs(P_new - P) / d[:, None] / d[None, :]).max())
        M_new = np.linalg.solve(C @ P_new @ C.T + R, C @ P_new).T
        if not (change < last
                and np.abs(np.linalg.eigvals(Phi @ (eye - M_new @ C))).max() < 1.0):
            break
        P, M, last = P_new, M_new, change
        if change < 1e-13:
            break
    err = Phi @ (eye - M @ C)
    others = np.setdiff1d(np.arange(sp.Phi.shape[0]), sp.i_x)
    radius = max(float(np.abs(np.linalg.eigvals(err)).max()),
                 float(np.abs(np.linalg.eigvals(sp.Phi[np.ix_(others, others)])).max()))
    f = _Filter(M, P, radius)
    if len(_FILTERS) > 32:
        _FILTERS.clear()
    _FILTERS[id(sp)] = (sp, f)
    return f


# ----------------------------------------------------------------------------- controller


def lqg_design(sp: SampledPlant, design: Design | LqrProblem, *,
               gain: Literal["discrete", "continuous"] = "discrete") -> LqgController:
    """The sampled LQG controller of a CM or ADM design on a sampled plant.

    Parameters
    ----------
    sp : SampledPlant
        From :func:`~halfcar_tune.compute.sampled.sample_plant`.
    design : Design or LqrProblem
        The weighted problem (a design's :attr:`~halfcar_tune.compute.design.Design.problem`).
    gain : {"discrete", "continuous"}
        ``discrete`` (default): :func:`discrete_lqr`; ``continuous``: the design's own
        continuous gain on the (predicted) plant state, zero on the actuator forces (what
        the issue's first measurements applied; it can make the sampled loop unstable).

    Raises
    ------
    DesignError
        A passive design, or no stabilising solution.
    EvaluationError
        The Kalman filter cannot be computed.
    """
    if isinstance(design, Design):
        if design.problem is None:
            raise DesignError("a passive design has no controller to sample")
        problem, K_cont = design.problem, design.K
    else:
        problem, K_cont = design, None
    nx = sp.i_x.size
    if gain == "discrete":
        K = discrete_lqr(sp, problem)
    elif gain == "continuous":
        if K_cont is None:
            raise DesignError("gain='continuous' needs a Design")
        K = np.zeros((2, nx))
        K[:, :12] = K_cont
    else:
        raise DesignError(f"unknown gain {gain!r} (known: discrete, continuous)")
    return _controller(sp, K)


def controller_of_gain(sp: SampledPlant, K: Array) -> LqgController:
    """The controller that applies the regulator gain ``K`` [N per state unit] to the
    ``d``-step prediction of the Kalman-filtered state, ``u[k] = -K E[s[k+d] | y[0..k]]``.

    ``K`` is (2, nx) over the regulated state (plant, actuator forces) or (2, ns) over the
    whole design state (road filter and delay states included: the output-feedback bound's
    optimal controller).

    Raises
    ------
    ParameterError
        ``K`` has neither shape.
    """
    K = np.asarray(K, dtype=float)
    if K.shape not in ((2, sp.i_x.size), (2, sp.i_s.size)):
        raise ParameterError(f"a gain of shape {K.shape} fits neither the regulated state "
                             f"(2, {sp.i_x.size}) nor the design state (2, {sp.i_s.size})")
    return _controller(sp, K)


def _controller(sp: SampledPlant, K: Array) -> LqgController:
    filt = _filter(sp)
    i = sp.i_s
    ns = i.size
    Phi = sp.Phi[np.ix_(i, i)]
    Gam = sp.Gam[i]
    Cs = sp.Cy[:, i]
    Ds = sp.Dy
    M = filt.M
    ny = Cs.shape[0]
    d = sp.delay_samples
    sees_force = bool(np.any(Ds != 0))
    L = d + (1 if sees_force else 0)
    if K.shape[1] == ns:
        Ks = K
    else:
        pos = np.searchsorted(i, sp.i_x)  # the regulated states' places in s
        Ks = np.zeros((2, ns))
        Ks[:, pos] = K

    def sel(j: int) -> Array:  # c_j = u[k - j], j = 1..L, as rows over c
        S = np.zeros((2, 2 * L))
        S[:, 2 * (j - 1):2 * j] = np.eye(2)
        return S

    Sh = sel(d + 1) if sees_force else np.zeros((2, 2 * L))
    Sa = sel(d) if d >= 1 else np.zeros((2, 2 * L))
    Phid = np.linalg.matrix_power(Phi, d)
    Pc = np.zeros((ns, 2 * L))
    for j in range(d):  # a[k+j] = u[k+j-d] = c_{d-j}
        Pc += np.linalg.matrix_power(Phi, d - 1 - j) @ Gam @ sel(d - j)
    Kp = Ks @ Phid
    IMC = np.eye(ns) - M @ Cs
    # filtered state s[k|k] = IMC s + Fc c + M y
    Fc = -M @ Ds @ Sh
    Cc = np.hstack([-Kp @ IMC, -Kp @ Fc - Ks @ Pc])
    Dc = -Kp @ M
    nc = ns + 2 * L
    A = np.zeros((nc, nc))
    B = np.zeros((nc, ny))
    A[:ns, :ns] = Phi @ IMC
    A[:ns, ns:] = Phi @ Fc
    B[:ns] = Phi @ M
    if d == 0:
        A[:ns] += Gam @ Cc
        B[:ns] += Gam @ Dc
    else:
        A[:ns, ns:] += Gam @ Sa
    if L:
        A[ns:ns + 2] = Cc
        B[ns:ns + 2] = Dc
        for j in range(1, L):
            A[ns + 2 * j:ns + 2 * j + 2, ns + 2 * (j - 1):ns + 2 * j] = np.eye(2)
    G = np.zeros((nc, 2))
    if d == 0:
        G[:ns] = Gam
    if L:
        G[ns:ns + 2] = np.eye(2)
    pad = np.zeros((2, ns))
    return LqgController(
        A=A, B=B, C=Cc, D=Dc, sample_time=sp.sample_time, delay_samples=d,
        inputs=sp.meas.names, input_units=sp.meas.units, K=K, buffer=L, command_input=G,
        apply_row=np.hstack([pad, Sa]) if d >= 1 else np.zeros((2, 0)),
        held_row=np.hstack([pad, Sh]),
    )


def _dlyap_doubling(A: Array, Q: Array) -> Array | None:
    """``X = sum_k A^k Q A'^k`` by squaring (Smith's doubling), or None if it does not
    converge in 64 squarings.

    Converged when the last term is below 1e-16 of every entry's scale ``sqrt(X_ii X_jj)``
    (the states span metres to newtons: a test on ``max |X|`` alone stops while the small
    states' variances are still wrong by 1e-6)."""
    X = Q.copy()
    Ak = A.copy()
    for _ in range(64):
        term = Ak @ X @ Ak.T
        X += term
        d = np.sqrt(np.abs(np.diag(X)))
        d = np.maximum(d, 1e-300 + 1e-30 * float(d.max()))
        small = float((np.abs(term) / d[:, None] / d[None, :]).max())
        if not math.isfinite(small):
            return None
        if small <= 1e-16:
            return X
        Ak = Ak @ Ak
    return None
