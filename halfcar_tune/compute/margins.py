"""Disk margins and the slowest mode of the loop the car runs.

The **balanced disk margin** (skew 0; MATLAB's ``diskmargin``, python-control's
``disk_margins``) of a loop broken at the actuator inputs: with the loop transfer ``L`` in
negative feedback, ``S = (I + L)^-1`` and ``T = L S``,

.. math::

    \\alpha = 1 / \\max_\\omega \\mu_\\Delta\\big((S - T) / 2\\big),

``mu`` for a diagonal complex perturbation, one scalar per channel (multi-loop: the channels
perturbed simultaneously and independently). The loop stays stable for every simultaneous
gain-and-phase change ``(1 + delta / 2) / (1 - delta / 2)``, complex ``|delta| < alpha``,
in each channel, in particular for every real gain in
``[(1 - alpha / 2) / (1 + alpha / 2), (1 + alpha / 2) / (1 - alpha / 2)]`` and every phase
within ``+-2 atan(alpha / 2)``.

For two channels ``mu`` is exact in closed form: for two complex scalar blocks the D-scaled
upper bound ``min_d sigma_max(D M D^-1)`` equals ``mu``, and as ``sigma_max`` is invariant
under transposition and log-convex in ``log d`` the minimum lies where the two off-diagonal
entries have equal magnitude (:func:`mu_diagonal`, tested against slycot's ``ab13md``).

The loops (:func:`state_feedback_loop`, :func:`lqg_loop`) are frequency responses of the
physical loop: for the sampled controller the plant input is the force actually applied and
the accelerometers see that force (not the controller's memory of its command), so a gain
error of the actuators enters everywhere it acts.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.errors import EvaluationError

__all__ = [
    "DiskMargin",
    "LoopResponse",
    "disk_gain_range",
    "disk_margin",
    "disk_margin_at",
    "lqg_loop",
    "mu_diagonal",
    "sampled_loop",
    "slowest_time_constant",
    "slowest_time_constant_discrete",
    "state_feedback_loop",
]

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


def disk_gain_range(alpha: float) -> tuple[float, float, float]:
    """``(gain_low, gain_high, phase)`` a balanced disk margin ``alpha`` guarantees: every
    real gain in ``[gain_low, gain_high]`` [-] and every phase within ``+-phase`` [deg], in
    each channel at once (``alpha >= 2``: every gain above 0, phase 90 deg)."""
    if not alpha > 0:
        return 1.0, 1.0, 0.0
    if alpha >= 2:
        return 0.0, math.inf, 90.0
    low = (1 - alpha / 2) / (1 + alpha / 2)
    return low, 1 / low, math.degrees(2 * math.atan(alpha / 2))


@dataclass(frozen=True)
class DiskMargin:
    """The balanced multi-loop disk margin of a loop, and its curve over frequency."""

    alpha: float
    """Disk margin [-]: the least ``1 / mu((S - T) / 2)`` over frequency (0: unstable loop)."""
    frequency: float
    """Where the least margin is [Hz]."""
    frequencies: Array
    """The frequency grid of :attr:`curve` [Hz]."""
    curve: Array
    """``1 / mu((S - T) / 2)`` at each of :attr:`frequencies` [-]."""
    stable: bool
    """The nominal closed loop is stable (otherwise :attr:`alpha` is 0)."""
    dips: tuple[float, ...] = ()
    """The refined least point of every dip of the curve near the least one [Hz] (the
    frequencies where a small change of the loop moves :attr:`alpha`:
    :func:`disk_margin_at`)."""

    @property
    def gain_db(self) -> float:
        """The simultaneous gain margin it guarantees, ``+-`` [dB] (inf for alpha >= 2)."""
        _, high, _ = disk_gain_range(self.alpha)
        return 20 * math.log10(high) if math.isfinite(high) else math.inf

    @property
    def phase_deg(self) -> float:
        """The simultaneous phase margin it guarantees, ``+-`` [deg]."""
        return disk_gain_range(self.alpha)[2]

    @property
    def gain_range(self) -> tuple[float, float]:
        """Every actuator gain in this range keeps the loop stable, all channels at once [-]."""
        low, high, _ = disk_gain_range(self.alpha)
        return low, high


def mu_diagonal(M: CArray) -> Array:
    """Structured singular value of ``M`` (..., m, m) for a diagonal complex perturbation
    (one complex scalar per channel), ``m`` 1 or 2: exact.

    For ``m = 1`` it is ``|M|``. For ``m = 2``, ``sigma_max`` of ``D M D^-1`` with
    ``D = diag(d, 1)`` and ``d = sqrt(|m21| / |m12|)`` (both off-diagonal entries then of
    magnitude ``sqrt(|m12 m21|)``); with an off-diagonal entry zero it is the larger diagonal
    entry's magnitude.
    """
    M = np.asarray(M, dtype=complex)
    m = M.shape[-1]
    if m == 1:
        return np.asarray(np.abs(M[..., 0, 0]), dtype=float)
    if m != 2:
        raise EvaluationError(f"mu_diagonal: 1 or 2 channels, got {m}")
    a12, a21 = np.abs(M[..., 0, 1]), np.abs(M[..., 1, 0])
    g = np.sqrt(a12 * a21)
    with np.errstate(invalid="ignore", divide="ignore"):
        p12 = np.where(a12 > 0, M[..., 0, 1] / np.where(a12 > 0, a12, 1.0), 0.0)
        p21 = np.where(a21 > 0, M[..., 1, 0] / np.where(a21 > 0, a21, 1.0), 0.0)
    B = np.empty_like(M)
    B[..., 0, 0], B[..., 1, 1] = M[..., 0, 0], M[..., 1, 1]
    B[..., 0, 1], B[..., 1, 0] = g * p12, g * p21
    return np.asarray(np.linalg.svd(B, compute_uv=False)[..., 0], dtype=float)


LoopResponse = Callable[[Array], CArray]
"""``L(f)``: the loop transfer (negative feedback) at the frequencies ``f`` [Hz], (n, m, m)."""


def _balanced_inverse_mu(L: CArray) -> Array:
    m = L.shape[-1]
    eye = np.eye(m)
    S = np.linalg.inv(eye + L)
    return 1.0 / np.maximum(mu_diagonal(S - 0.5 * eye), 1e-300)


DIP_TOLERANCE = 0.05
"""Every local minimum of the grid within this fraction of the least grid value is refined
(the curve of a tuned loop often has two dips of near-equal depth)."""


def disk_margin(loop: LoopResponse, *, stable: bool, f_min: float, f_max: float,
                points: int = 150, rounds: int = 3) -> DiskMargin:
    """The balanced disk margin of ``loop`` over ``[f_min, f_max]`` [Hz].

    A log grid of ``points`` frequencies, then, around every local minimum of the grid within
    :data:`DIP_TOLERANCE` of the least grid value, ``rounds`` finer grids of 17 points (in log
    frequency) over the two grid intervals beside it, each round's interval an eighth of the
    last, and a parabola through the last three points: the curve is smooth, so the grid
    only has to bracket its minima. Refining the least grid point alone overstated the margin
    where two dips of near-equal depth lie on the curve (the other one stood at its coarse
    grid value) and made it jump as the grid's choice flipped. ``stable`` is the nominal
    closed loop's stability (a margin means nothing otherwise: the margin is then 0).
    """
    f = np.geomspace(f_min, f_max, points)
    curve = _balanced_inverse_mu(loop(f))
    if not stable:
        return DiskMargin(alpha=0.0, frequency=math.nan, frequencies=f, curve=curve,
                          stable=False)
    i = int(np.argmin(curve))
    best_f, best = float(f[i]), float(curve[i])
    inner = (curve[1:-1] <= curve[:-2]) & (curve[1:-1] <= curve[2:])
    dips = [i] + [int(k) + 1 for k in np.flatnonzero(inner)
                  if int(k) + 1 != i and curve[int(k) + 1] <= best * (1 + DIP_TOLERANCE)]
    refined = []
    for i in dips:
        fi, vi = _refine_dip(loop, f, float(curve[i]), i, rounds, f_min, f_max)
        refined.append(fi)
        if vi < best:
            best_f, best = fi, vi
    return DiskMargin(alpha=best, frequency=best_f, frequencies=f, curve=curve, stable=True,
                      dips=tuple(refined))


def disk_margin_at(loops: Sequence[LoopResponse], dips: Sequence[float]) -> Array:
    """The least ``1 / mu((S - T) / 2)`` of each loop of ``loops`` over the frequencies
    ``dips`` [Hz] alone: for loops near one whose :class:`DiskMargin` has these
    :attr:`~DiskMargin.dips`, their disk margins to first order in the change (the least
    point moves, but the value at a minimum is stationary in the frequency), at the cost of
    a few frequencies instead of the whole grid. Used for the margin's derivatives."""
    f = np.asarray(dips, dtype=float)
    return np.array([float(_balanced_inverse_mu(loop(f)).min()) for loop in loops])


def _refine_dip(loop: LoopResponse, f: Array, value: float, i: int, rounds: int,
                f_min: float, f_max: float) -> tuple[float, float]:
    """The least point [Hz] and value of ``1/mu`` near grid point ``i`` of ``f``, whose value
    is ``value`` (:func:`disk_margin`'s finer grids and parabola)."""
    points = f.size
    best_f, best = float(f[i]), value
    lo, hi = math.log(f[max(i - 1, 0)]), math.log(f[min(i + 1, points - 1)])
    for _ in range(rounds):
        lf = np.linspace(lo, hi, 17)
        c = _balanced_inverse_mu(loop(np.exp(lf)))
        j = int(np.argmin(c))
        if c[j] < best:
            best_f, best = math.exp(float(lf[j])), float(c[j])
        step = (hi - lo) / 16
        if 0 < j < 16:  # a parabola through the least point and its neighbours
            a, b, cc = float(c[j - 1]), float(c[j]), float(c[j + 1])
            den = a - 2 * b + cc
            if den > 0:
                x = float(lf[j]) + 0.5 * step * (a - cc) / den
                v = float(_balanced_inverse_mu(loop(np.array([math.exp(x)])))[0])
                if v < best:
                    best_f, best = math.exp(x), v
        lo, hi = float(lf[j]) - step, float(lf[j]) + step
        lo, hi = max(lo, math.log(f_min)), min(hi, math.log(f_max))
    return best_f, best


_MODAL: dict[bytes, tuple[CArray, CArray, CArray]] = {}


def _modal(A: Array, B: Array) -> tuple[CArray, CArray, CArray] | None:
    """``(lam, V, W)`` with ``(s I - A)^-1 B = V diag(1 / (s - lam)) W`` (cached per
    matrices), or None where ``A``'s eigenvectors are too ill-conditioned to trust."""
    key = A.tobytes() + B.tobytes()
    hit = _MODAL.get(key)
    if hit is not None:
        return hit
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) > 1e8:
        return None
    out = (lam.astype(np.complex128), V.astype(np.complex128),
           np.linalg.solve(V, B).astype(np.complex128))
    if len(_MODAL) > 64:
        _MODAL.clear()
    _MODAL[key] = out
    return out


def _resolvent(A: Array, B: Array, s: CArray, *, modal: bool = True) -> CArray:
    """``(s I - A)^-1 B`` at each of ``s``, (n_s, n, m): modal where ``A`` allows (and
    ``modal``: a matrix met again and again, the plant's; not a design's own)."""
    m = _modal(A, B) if modal else None
    if m is None:
        n = A.shape[0]
        return np.asarray(np.linalg.solve(s[:, None, None] * np.eye(n) - A,
                                          np.broadcast_to(B, (s.size, *B.shape))),
                          dtype=complex)
    lam, V, W = m
    return np.asarray(np.einsum("ij,fj,jk->fik", V, 1.0 / (s[:, None] - lam), W),
                      dtype=complex)


def state_feedback_loop(A: Array, B: Array, K: Array, *,
                        actuator_bandwidth: float | None = None) -> LoopResponse:
    """The loop of ``u = -K x`` on ``x' = A x + B f`` broken at the actuator inputs.

    ``L(s) = K (s I - A)^-1 B a(s)`` with ``a(s) = 1`` for an ideal force source or
    ``a(s) = w_b / (s + w_b)``, ``w_b = 2 pi actuator_bandwidth``, for a first-order lag
    (``actuator_bandwidth`` [Hz]).
    """

    modal = _modal(A, B)
    # the gain's view of the plant's modes, formed once: K V
    kvw = None if modal is None else (modal[0], K @ modal[1], modal[2])

    def L(f: Array) -> CArray:
        s = 2j * np.pi * np.asarray(f, dtype=float)
        if kvw is None:
            out = np.asarray(K @ _resolvent(A, B, s, modal=False), dtype=complex)
        else:
            lam, KV, W = kvw
            out = np.asarray(np.einsum("ij,fj,jk->fik", KV, 1.0 / (s[:, None] - lam), W),
                             dtype=complex)
        if actuator_bandwidth is not None:
            wb = 2 * np.pi * actuator_bandwidth
            out = out * (wb / (s + wb))[:, None, None]
        return out

    return L


def lqg_loop(Phi: Array, Gam: Array, Cy: Array, Dy: Array, Ac: Array, Bc: Array,
             Cc: Array, Dc: Array, sample_time: float) -> LoopResponse:
    """The sampled loop broken at the actuator inputs.

    Plant, from the force applied over sample ``k`` (``a[k]``) to the sensors:
    ``z[k+1] = Phi z[k] + Gam a[k]``, ``y[k] = Cy z[k] + Dy a[k-1]`` (the accelerometers see
    the force acting up to the sample, the one applied over the previous interval; ``Dy`` zero
    with an actuator lag, whose force is a state of ``z``), so ``P(z) = Cy (z I - Phi)^-1 Gam
    + Dy / z``. Controller, from the sensors to the force applied: ``xc[k+1] = Ac xc[k] + Bc
    y[k]``, ``a[k] = Cc xc[k] + Dc y[k]``. The loop in negative feedback is
    ``L(z) = -K(z) P(z)`` at ``z = exp(j 2 pi f T)``.
    """

    def L(f: Array) -> CArray:
        z = np.exp(2j * np.pi * np.asarray(f, dtype=float) * sample_time)
        P = Cy @ _resolvent(Phi, Gam, z) + Dy[None] / z[:, None, None]
        Kz = Cc @ _resolvent(Ac, Bc, z, modal=False) + Dc
        return np.asarray(-(Kz @ P), dtype=complex)

    return L


def sampled_loop(sp: SampledPlant, ctrl: LqgController) -> LoopResponse:
    """:func:`lqg_loop` of the sampled controller ``ctrl`` on ``sp``: the force applied is
    the delayed command (``apply_row`` of the controller state) with a delay, the command
    itself without one."""
    if sp.delay_samples > 0:
        Cc, Dc = ctrl.apply_row, np.zeros((ctrl.apply_row.shape[0], sp.Cy.shape[0]))
    else:
        Cc, Dc = ctrl.C, ctrl.D
    return lqg_loop(sp.Phi, sp.Gam, sp.Cy, sp.Dy, ctrl.A, ctrl.B, Cc, Dc, sp.sample_time)


def slowest_time_constant(eigvals: CArray) -> float:
    """``1 / min(-Re lambda)`` over the continuous closed-loop eigenvalues [s] (inf when one
    is not in the open left half-plane)."""
    sigma = float(np.min(-np.asarray(eigvals).real))
    return 1.0 / sigma if sigma > 0 else math.inf


def slowest_time_constant_discrete(eigvals: CArray, sample_time: float) -> float:
    """``-T / ln |z|`` of the discrete closed-loop eigenvalue nearest the unit circle [s]
    (inf when one is on or outside it; a mode at 0 has time constant 0)."""
    r = float(np.max(np.abs(np.asarray(eigvals))))
    if r >= 1:
        return math.inf
    return -sample_time / math.log(r) if r > 0 else 0.0
