"""The second and third methods of the x90: independent of the covariance of
:mod:`halfcar_tune.compute.evaluate`, against which the tests check it.

:func:`frequency_domain_x90` integrates the exact frequency response (the true rear-wheel
delay ``e^{-j w tau}``, no Pade approximant) against the road's PSD;
:func:`exact_delay_x90` computes the covariance of the true delay exactly from one larger
Lyapunov equation and a matrix exponential. The evaluation's docstring gives the agreement
measured.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import VARIABLES, plant_outputs
from halfcar_tune.compute.evaluate import LAMBDA90, _x90_of_variances
from halfcar_tune.errors import EvaluationError
from halfcar_tune.model.iso2631 import wk_filter
from halfcar_tune.model.road import RoadParams
from halfcar_tune.model.vehicle import HalfCar

__all__ = ["exact_delay_x90", "frequency_domain_x90", "frequency_response"]


def frequency_response(
    car: HalfCar, road: RoadParams, K: NDArray[np.float64], f: NDArray[np.float64]
) -> dict[str, NDArray[np.complex128]]:
    """Response of every variable per unit front-wheel road height, at frequencies ``f`` [Hz].

    The rear wheel sees ``e^{-j 2 pi f tau}`` of the front road (exact delay) and the road
    rates enter as ``j w y``; units are those of each variable per metre of road.
    """
    w = 2 * math.pi * np.asarray(f, dtype=float)
    tau = road.delay(car.params.wheelbase)
    delay = np.exp(-1j * w * tau)
    Acl = car.A - car.B @ K
    n = Acl.shape[0]
    wvec = np.stack([np.ones_like(delay), delay, 1j * w, 1j * w * delay], axis=1)  # (F, 4)
    rhs = wvec @ car.G.T  # (F, n)
    M = (1j * w)[:, None, None] * np.eye(n) - Acl
    X = np.linalg.solve(M, rhs[..., None])[..., 0]  # (F, n)
    Cx, Dy = plant_outputs(car)
    H = X @ Cx.T + np.stack([np.ones_like(delay), delay], axis=1) @ Dy.T  # (F, 16)
    r1, r2 = (VARIABLES.index(v) for v in ("f1", "f2"))
    H[:, [r1, r2]] = -X @ K.T
    wk = wk_filter().frequency_response(f)
    for acc, weighted in (("xp1_acc", "xp1_acc_wk"), ("xp2_acc", "xp2_acc_wk")):
        H[:, VARIABLES.index(weighted)] = wk * H[:, VARIABLES.index(acc)]
    return {name: H[:, i] for i, name in enumerate(VARIABLES)}


def frequency_domain_x90(
    car: HalfCar,
    road: RoadParams,
    K: NDArray[np.float64],
    *,
    f_min: float = 1e-5,
    f_max: float = 1e4,
    points: int = 60_000,
) -> NDArray[np.float64]:
    """x90 of every variable by integrating the exact frequency response against the road PSD.

    ``sigma^2 = int_0^inf |H(f)|^2 G(f) df`` with ``G`` the one-sided temporal PSD of the front
    road height and ``H`` from :func:`frequency_response`. Trapezoidal rule in ``log f`` on
    ``points`` nodes, plus the ``1/f^2`` tail above ``f_max``. A response with a resonance
    near or above ``f_max`` (a tyre of 1e12 N/m hops at 13 to 17 kHz, with a damping ratio of
    7e-5) is not resolved: use :func:`exact_delay_x90` there.
    """
    f = np.geomspace(f_min, f_max, points)
    cols = frequency_response(car, road, K, f)
    G = road.temporal_psd(f)
    out = np.empty(len(VARIABLES))
    lnf = np.log(f)
    for i, name in enumerate(VARIABLES):
        integrand = np.abs(cols[name]) ** 2 * G * f  # d sigma^2 / d ln f
        var = np.trapezoid(integrand, lnf) + integrand[-1]  # tail: |H|^2 G ~ f^-2 above f_max
        out[i] = LAMBDA90 * math.sqrt(var)
    return out


def exact_delay_x90(car: HalfCar, road: RoadParams, K: NDArray[np.float64]) -> NDArray[np.float64]:
    """x90 of every variable for the true wheelbase delay, without a Pade approximation.

    The closed loop is linear, so the response is ``z(t) = c1 s(t) + c2 s(t - tau)`` where
    ``s = [r, x_f, x_r, wk(x_f), wk(x_r)]`` is driven by the road noise alone: ``r`` the
    front road height, ``x_f`` the plant (``A - B K``) driven by the front road through
    ``G[:, 0]`` and ``G[:, 2]``, ``x_r`` another copy driven by the same (undelayed) road
    through the rear columns ``G[:, 1]``, ``G[:, 3]``, and a Wk filter on each copy's
    passenger accelerations; ``c1`` reads the front part, ``c2`` the rear part, delayed by
    ``tau``. With ``S`` the stationary covariance of ``s`` (a Lyapunov equation of 57 states),
    ``E[s(t) s(t - tau)'] = expm(F tau) S``, so that

    ``var z = c1 S c1' + c2 S c2' + 2 c1 expm(F tau) S c2'``

    exactly. A reference for tests: about 2 ms a design, against 0.3 ms for the design and
    :func:`covariance_x90` together.

    Parameters
    ----------
    car : HalfCar
        Plant matrices.
    road : RoadParams
        Road spectrum and speed (its delay ``tau = (b1 + b2) / V`` [s]).
    K : ndarray (2, 12)
        State-feedback gain, ``u = -K x`` [N per unit of state].

    Returns
    -------
    ndarray (16,)
        x90 of :data:`~halfcar_tune.compute.augmented.VARIABLES` in SI units.

    Raises
    ------
    EvaluationError
        The closed loop is unstable or the covariance equation fails.
    """
    tau = road.delay(car.params.wheelbase)
    a, W = road.pole, road.noise_intensity
    wk = wk_filter()
    Acl = car.A - car.B @ K
    if np.max(np.linalg.eigvals(Acl).real) >= 0:
        raise EvaluationError("the closed loop is unstable")
    n, nw = Acl.shape[0], wk.A.shape[0]
    g1, g2, g3, g4 = (car.G[:, j] for j in range(4))
    V = car.passenger_acceleration_rows
    jf, jr = slice(1, 1 + n), slice(1 + n, 1 + 2 * n)
    wks = [slice(1 + 2 * n + k * nw, 1 + 2 * n + (k + 1) * nw) for k in range(4)]
    N = 1 + 2 * n + 4 * nw
    F = np.zeros((N, N))
    e = np.zeros(N)
    F[0, 0], e[0] = -a, 1.0  # r' = -a r + xi, so y' = -a r + xi enters through g3, g4
    for blk, gy, gv in ((jf, g1, g3), (jr, g2, g4)):
        F[blk, blk] = Acl
        F[blk, 0] = gy - a * gv
        e[blk] = gv
    for blk, src, v in ((wks[0], jf, V[0]), (wks[1], jf, V[1]), (wks[2], jr, V[0]),
                        (wks[3], jr, V[1])):
        F[blk, blk] = wk.A
        F[blk, src] = np.outer(wk.B, v)
    Cx, Dy = plant_outputs(car)
    row = {name: i for i, name in enumerate(VARIABLES)}
    c1 = np.zeros((len(VARIABLES), N))
    c2 = np.zeros_like(c1)
    for c, blk, k, w1, w2 in ((c1, jf, 0, wks[0], wks[1]), (c2, jr, 1, wks[2], wks[3])):
        c[:, blk] = Cx
        c[:, 0] = Dy[:, k]
        c[row["f1"], blk], c[row["f2"], blk] = -K[0], -K[1]
        c[row["xp1_acc_wk"], w1] = wk.C
        c[row["xp2_acc_wk"], w2] = wk.C
    _, (t, _) = sla.matrix_balance(F, permute=False, separate=True)
    try:
        Ss = sla.solve_continuous_lyapunov(F / t[:, None] * t[None, :],
                                           -W * np.outer(e / t, e / t))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise EvaluationError(f"covariance equation failed: {exc}") from None
    S = Ss * t[:, None] * t[None, :]
    S = (S + S.T) / 2
    var = (np.einsum("ij,jk,ik->i", c1, S, c1) + np.einsum("ij,jk,ik->i", c2, S, c2)
           + 2 * np.einsum("ij,jk,ik->i", c1, sla.expm(F * tau) @ S, c2))
    return np.array(_x90_of_variances(var.tolist()))
