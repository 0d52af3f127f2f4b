"""The output-feedback bound: the least comfort any controller from the sensors can reach.

**What it bounds.** On a sampled plant (:class:`~halfcar_tune.compute.sampled.SampledPlant`:
the scenario's sensors, their noise, the sample rate, the computation delay of ``d``
samples and the actuator), take *every* causal controller: the command ``u[k]`` any function
(linear or not, time-varying or not) of the measurements ``y[0..k]`` and of its own past
commands, acting over ``[t_{k+d}, t_{k+d+1})``. The bound is the least comfort
``max(v_acc1, v_acc2)^(1/2)`` such a controller can reach in the stationary regime while every
other Table 3 variance is at most its cap, ``v_j <= 1``, where ``v_i = var_i / cap_i^2`` with
``cap_i = limit_i / 1.6449`` and the variances **at the sample instants**, as
:func:`~halfcar_tune.compute.lqg_statistics.evaluate_lqg` measures them. The buildability limits
that are x90 caps can be added (``caps``: the suspension travels, the tyre deflections, a force's
saturation cap); the structural ones (damping, step force, gain) are not imposed, so the
bound stays below every LQG design of a search that meets them. ``information="state"``
gives the same bound for a controller that reads the whole design state (plant, road
filter, delay states) exactly, at the same rate and delay: a controller of the sensors can
be emulated from the state with noise of its own, so that bound is never above the
sensors' one.

**How (Lagrangian duality).** For multipliers ``mu1 in [0, 1]`` and ``lambda_j >= 0``::

    g(mu, lambda) = min_ctrl [ mu1 v_acc1 + (1 - mu1) v_acc2 + sum_j lambda_j v_j ] - sum_j lambda_j

and every controller that meets the caps has ``max(v_acc1, v_acc2) >= g`` (weak duality: the
max is at least any convex combination, and each ``lambda_j (v_j - 1) <= 0``). So the value
at *any* multipliers is a valid bound; maximising ``g`` (concave) only tightens it. The inner
minimum is a stationary LQG problem with the at-sample stage cost ``s' Q s + u' R u``
(``Q = sum_i w_i r_i' r_i`` over the output rows ``r_i``, ``R`` the force weights of an
ideal actuator), whose optimum over every causal controller is, by the separation principle
(Gaussian noise, quadratic cost), the LQR gain ``K`` of the design state applied to the
``d``-step prediction of the Kalman-filtered state. Its statistics are exact:

* ``K`` from the discrete Riccati equation of ``(Phi, Gam, Q, R)`` on the design state;
* the prediction ``p[k] = E[s[k+d] | y[0..k]]`` obeys ``p+ = (Phi - Gam K) p + Phi^d nu``,
  with ``cov(nu) = P - P_post`` (the filter's a-priori minus a-posteriori error covariance,
  zero for the state information's posterior), so ``X_p`` solves one Lyapunov equation;
* the state is ``s = p + e`` with the prediction error ``e`` independent of ``p``, of
  covariance ``Sigma_d = Phi^d P_post Phi'^d + sum_{j<d} Phi^j Qw Phi'^j``;
* ``cov(s) = X_p + Sigma_d``; an ideal actuator's force variance is ``K X_p K'``.

The gradient of ``g`` is ``(v_acc1 - v_acc2, v_j - 1)`` (Danskin: the optimal controller is
unique), so L-BFGS-B maximises it in a few dozen Riccati solves. The problem is convex in the
closed-loop covariance (an SDP after Scherer's change of variables) and strictly feasible
when some controller meets the caps with room, so the dual maximum is its optimum; the SDP
itself is what the issue asked for, but Clarabel stopped on it with a numerical error and SCS
did not finish in 300 s on ``paper-sensors`` (the states span metres to m/s^2), while the dual
needs only the Riccati and Lyapunov solves the LQG evaluation already trusts. The controller
at the final multipliers is reported too: when it meets the caps its comfort brackets the
optimum from above.

With an actuator lag the command has no weight of its own (the forces are states); the
Riccati equation then needs one, and a command weight of ``1e-9`` of the force weights is
used: the bound is then that of the problem with that tiny command cost (the docs say so).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg as sla
import scipy.optimize as sopt
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import LAMBDA90
from halfcar_tune.compute.lqg import _dare_symplectic, _filter
from halfcar_tune.compute.lqg_statistics import _dlyap
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.errors import DesignError, EvaluationError, ParameterError, SolverError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Limits

__all__ = ["ACCELERATIONS", "DualValue", "OutputFeedbackBound", "dual_value",
           "output_feedback_bound"]

Array = NDArray[np.float64]

ACCELERATIONS = ("xp1_acc", "xp2_acc")
CONSTRAINED = tuple(v for v in TABLE3_VARIABLES if v not in ACCELERATIONS)
"""The variables capped at their limit (the accelerations are the objective)."""
LAG_COMMAND_WEIGHT = 1e-9
"""With an actuator lag: the command's weight relative to the mean force weight."""
RESTARTS = 8
"""Most L-BFGS-B runs of one maximisation (each from the best multipliers so far)."""
GAP_TOLERANCE = 1e-3
"""Relative primal-dual gap below which the bound is reported ``optimal``."""
CAP_TOLERANCE = 1e-4
"""Relative excess of a variance over its cap within which the controller at the final
multipliers counts as meeting it (the dual's controller sits on its active caps)."""
FORCE_MULTIPLIER_FLOOR = 1e-9
"""Least multiplier of a force cap (an ideal actuator's command needs a positive weight);
any multipliers give a valid bound, so a floor only restricts the maximisation."""


@dataclass(frozen=True, eq=False)
class _Model:
    """The design-state model of one sampled plant and one information pattern."""

    Phi: Array
    Gam: Array
    Qw: Array
    names: tuple[str, ...]
    """The variables: Table 3's ten, then the extra capped responses."""
    rows: Array
    """(n, ns): the variables over the design state (force rows zero for an ideal actuator,
    whose force is the command)."""
    caps2: Array
    """(n,): squared caps ``(x90 cap / LAMBDA90)^2`` [SI unit^2] (the accelerations': their
    limits, the objective's scale)."""
    innovation: Array
    """``cov(Phi^d nu)``: what a measurement adds to the prediction per sample."""
    sigma_d: Array
    """Covariance of the ``d``-step prediction error."""
    force_is_command: bool
    force_idx: tuple[int, int]
    scales: Array
    """The state scales ``t``: the model's state is ``s / t``."""
    force_scales: Array
    """The command scales (the force limits) [N]."""


@dataclass(frozen=True)
class DualValue:
    """The inner LQG problem of one set of output weights, solved exactly."""

    cost: float
    """``sum_i w_i var_i`` of the optimal controller [-]."""
    variance: Array
    """At-sample variances [SI unit^2] of the Table 3 variables, then of the extra capped
    responses in the order of the caps given."""
    K: Array
    """(2, ns) regulator gain over the design state, ``u = -K p``."""
    trace_cost: float
    """The same optimum by the separation formula ``tr(S Qw) + tr(K'(R + Gam'S Gam)K
    Sigma_d)``, ``S`` the value of the gain (a second method: equal to :attr:`cost` to
    rounding)."""


@dataclass(frozen=True)
class OutputFeedbackBound:
    """The least comfort [-] any causal controller with the given information reaches (see
    the module docstring)."""

    scenario: str
    information: str
    """``sensors`` (the scenario's, with their noise) or ``state`` (the whole design state,
    exactly)."""
    sample_rate: float
    """[Hz]."""
    delay_samples: int
    comfort: float
    """The bound: ``sqrt(g)`` at the final multipliers [-]."""
    achieved_comfort: float
    """Comfort of the LQG controller at the final multipliers [-]."""
    achieved_feasible: bool
    """Whether that controller meets every cap (to :data:`CAP_TOLERANCE`): then the optimum
    lies in
    ``[comfort, achieved_comfort]``."""
    x90: dict[str, float]
    """That controller's x90 of the Table 3 variables [SI units]."""
    multipliers: dict[str, float]
    """``mu1`` (on ``xp1_acc``) and one ``lambda`` per capped variable."""
    evaluations: int
    """Riccati solves the maximisation took."""
    status: str
    """``optimal (primal-dual gap G)`` when the controller at the final multipliers meets
    the caps and its comfort is within :data:`GAP_TOLERANCE` of the bound, ``within G of the
    optimum`` when it meets them with a wider gap, else why the maximisation stopped (the
    value is a valid bound either way)."""

    @property
    def gap(self) -> float:
        """``achieved / comfort - 1`` when the controller is feasible, else NaN."""
        return self.achieved_comfort / self.comfort - 1.0 if self.achieved_feasible else math.nan


def _caps(limits: Limits, extra: Mapping[str, float] | None) -> dict[str, float]:
    """x90 caps [SI]: the Table 3 limits, tightened or extended by ``extra``."""
    caps = dict(limits.as_dict())
    for name, value in (extra or {}).items():
        if name not in VARIABLES or name in ACCELERATIONS or name.endswith("_wk"):
            known = [v for v in VARIABLES if v not in ACCELERATIONS and not v.endswith("_wk")]
            raise ParameterError(f"no cap can be set on {name!r} (known: {', '.join(known)})")
        if not (value > 0 and math.isfinite(value)):
            raise ParameterError(f"the cap of {name} must be positive, got {value!r}")
        caps[name] = min(caps.get(name, math.inf), float(value))
    return caps


def _model(sp: SampledPlant, limits: Limits, information: str,
           extra: Mapping[str, float] | None = None) -> _Model:
    """The design-state model in scaled coordinates: each state divided by its passive
    standard deviation, each command by its force limit (unscaled, the Riccati solution
    spans 1e15 and the covariance formulas disagree in their second digit)."""
    i = sp.i_s
    Phi0 = sp.Phi[np.ix_(i, i)]
    Qw0 = sp.Qw[np.ix_(i, i)]
    X0 = _dlyap(Phi0, Qw0)
    t = np.sqrt(np.maximum(np.diag(X0), 1e-300 + 1e-24 * float(np.diag(X0).max())))
    fs = np.array([limits.f1, limits.f2])
    Phi = Phi0 / t[:, None] * t[None, :]
    Gam = sp.Gam[i] / t[:, None] * fs[None, :]
    Qw = Qw0 / t[:, None] / t[None, :]
    caps = _caps(limits, extra)
    names = (*TABLE3_VARIABLES, *(v for v in caps if v not in TABLE3_VARIABLES))
    idx = np.array([VARIABLES.index(v) for v in names], dtype=np.intp)
    rows = np.nan_to_num(sp.out[np.ix_(idx, i)], nan=0.0) * t[None, :]
    caps2 = np.array([(caps[v] / LAMBDA90) ** 2 for v in names])
    d = sp.delay_samples
    if information == "sensors":
        if np.any(sp.meas.e != 0):
            raise ParameterError("the output-feedback bound needs sensor noise independent of "
                                 "the road's (a sensor that reads the road's white noise)")
        f = _filter(sp)
        C = sp.Cy[:, i]
        P0 = f.P
        post0 = P0 - f.M @ C @ P0
        P = P0 / t[:, None] / t[None, :]
        post = post0 / t[:, None] / t[None, :]
        post = 0.5 * (post + post.T)
    elif information == "state":
        post = np.zeros_like(Qw)
        P = Qw
    else:
        raise ParameterError(f"unknown information {information!r} (known: sensors, state)")
    Phid = np.linalg.matrix_power(Phi, d)
    innov = Phid @ (P - post) @ Phid.T
    sigma = Phid @ post @ Phid.T
    Pj = np.eye(Phi.shape[0])
    for _ in range(d):
        sigma = sigma + Pj @ Qw @ Pj.T
        Pj = Phi @ Pj
    fi = (TABLE3_VARIABLES.index("f1"), TABLE3_VARIABLES.index("f2"))
    return _Model(Phi=Phi, Gam=Gam, Qw=Qw, names=names, rows=rows, caps2=caps2,
                  innovation=0.5 * (innov + innov.T), sigma_d=0.5 * (sigma + sigma.T),
                  force_is_command=sp.force_is_command, force_idx=fi, scales=t,
                  force_scales=fs)


def _policy_iteration(m: _Model, Q: Array, R: Array, K: Array, *, steps: int = 30
                      ) -> tuple[Array, Array]:
    """Hewer's policy iteration from a stabilising ``K``: the value ``S`` of the policy
    (``S = Acl' S Acl + Q + K'RK``), then the gain that is optimal for it, until the gain
    stops changing (to 1e-12) or ``steps`` are done. Every iterate stabilises (Hewer 1971);
    it polishes the Riccati solvers' gain (with an actuator lag the equation is so
    ill-conditioned that their solution is indefinite) and stands in for them where they
    fail, from the last multipliers' gain. Returns ``(S, K)``, ``S`` the value of ``K``."""
    S = np.zeros_like(Q)
    for _ in range(steps):
        Acl = m.Phi - m.Gam @ K
        S = _dlyap(Acl.T, Q + K.T @ R @ K)
        H = R + m.Gam.T @ S @ m.Gam
        K_new = np.linalg.solve(H, m.Gam.T @ S @ m.Phi)
        change = float(np.abs(K_new - K).max()) / max(float(np.abs(K).max()), 1e-300)
        if not float(np.abs(np.linalg.eigvals(m.Phi - m.Gam @ K_new)).max()) < 1.0:
            break  # rounding at the edge: keep the last stabilising gain and its value
        K = np.asarray(K_new, dtype=np.float64)
        if change < 1e-12:
            break
    S = _dlyap((m.Phi - m.Gam @ K).T, Q + K.T @ R @ K)
    return 0.5 * (S + S.T), K


def _riccati_gain(m: _Model, Q: Array, R: Array) -> Array | None:
    """The stabilising gain of the discrete Riccati equation (symplectic eigenvectors, else
    scipy), or None when both fail or give a gain that does not stabilise."""
    S = _dare_symplectic(m.Phi, m.Gam, Q, R, np.zeros((Q.shape[0], 2)))
    if S is None:
        try:
            S = sla.solve_discrete_are(m.Phi, m.Gam, Q, R)
        except (np.linalg.LinAlgError, ValueError):
            return None
    K = np.linalg.solve(R + m.Gam.T @ S @ m.Gam, m.Gam.T @ S @ m.Phi)
    if not (np.all(np.isfinite(K))
            and float(np.abs(np.linalg.eigvals(m.Phi - m.Gam @ K)).max()) < 1.0):
        return None
    return np.asarray(K)


def _solve(m: _Model, w: Array, warm: Array | None = None) -> tuple[DualValue, Array]:
    """The optimal controller of the output weights ``w`` (one per variable) [1/unit^2] and
    its exact variances; with it, the gain in the model's scaled coordinates (a warm start
    for the next weights: :func:`_policy_iteration` from it where the Riccati solvers
    fail)."""
    Q = (m.rows.T * w) @ m.rows
    Q = 0.5 * (Q + Q.T)
    if m.force_is_command:
        R = np.diag([w[m.force_idx[0]], w[m.force_idx[1]]]) * m.force_scales**2
    else:
        R = (LAG_COMMAND_WEIGHT * max(float(w[list(m.force_idx)].mean()), 1e-300)
             * np.diag(m.force_scales**2))
    K0 = _riccati_gain(m, Q, R)
    if K0 is None and warm is not None and float(
            np.abs(np.linalg.eigvals(m.Phi - m.Gam @ warm)).max()) < 1.0:
        K0 = warm
    if K0 is None:
        raise DesignError("the bound's Riccati equation has no stabilising solution")
    S, K = _policy_iteration(m, Q, R, K0)
    H = R + m.Gam.T @ S @ m.Gam
    Acl = m.Phi - m.Gam @ K
    Xp = _dlyap(Acl, m.innovation)
    X = Xp + m.sigma_d
    var = np.einsum("ij,jk,ik->i", m.rows, X, m.rows)
    if m.force_is_command:
        fv = np.einsum("ij,jk,ik->i", K, Xp, K)
        var[list(m.force_idx)] = fv * m.force_scales**2
        u_cost = float(R[0, 0] * fv[0] + R[1, 1] * fv[1])
    else:
        u_cost = float(np.trace(R @ K @ Xp @ K.T))
    cost = float(np.trace(Q @ X)) + u_cost
    trace = float(np.trace(S @ m.Qw) + np.trace(K.T @ H @ K @ m.sigma_d))
    if not (np.all(np.isfinite(var)) and math.isfinite(cost)):
        raise EvaluationError("the bound's covariance is not finite")
    K_si = (K * m.force_scales[:, None]) / m.scales[None, :]
    return DualValue(cost=cost, variance=np.asarray(var), K=K_si, trace_cost=trace), K


def dual_value(sp: SampledPlant, limits: Limits, weights: dict[str, float], *,
               information: Literal["sensors", "state"] = "sensors",
               caps: Mapping[str, float] | None = None) -> DualValue:
    """The exact optimum over every causal controller of ``sum_i w_i var_i`` [-] (the inner
    problem of the bound) for weights ``w_i`` [1/unit^2] on the Table 3 variables (missing
    ones zero).

    Raises
    ------
    ParameterError
        An unknown variable or a negative weight.
    """
    m = _model(sp, limits, information, caps)
    w = np.zeros(len(m.names))
    for name, value in weights.items():
        if name not in m.names:
            raise ParameterError(f"unknown variable {name!r} (known: {', '.join(m.names)})")
        if not (value >= 0 and math.isfinite(value)):
            raise ParameterError(f"weight of {name} must be >= 0, got {value!r}")
        w[m.names.index(name)] = value
    return _solve(m, w)[0]


def output_feedback_bound(sp: SampledPlant, limits: Limits, *, scenario: str = "",
                          information: Literal["sensors", "state"] = "sensors",
                          caps: Mapping[str, float] | None = None,
                          max_evaluations: int = 400) -> OutputFeedbackBound:
    """Maximise the dual function over the multipliers (L-BFGS-B, exact gradients).

    Parameters
    ----------
    sp : SampledPlant
        The sampled plant, without the Wk filters (the raw comfort).
    limits : Limits
        The Table 3 limits [SI units].
    caps : mapping, optional
        More x90 caps [SI units] on responses of
        :data:`~halfcar_tune.compute.augmented.VARIABLES` (the tyre deflections, the
        suspension travels), or tighter ones on Table 3 variables (a force's saturation cap):
        the least of a cap and its Table 3 limit holds.
    information : {"sensors", "state"}
        What the controller reads (see the module docstring).

    Raises
    ------
    SolverError
        The maximisation found no multipliers at which the inner problem solves.
    """
    m = _model(sp, limits, information, caps)
    constrained = [v for v in m.names if v not in ACCELERATIONS]
    ia = [m.names.index(v) for v in ACCELERATIONS]
    ic = [m.names.index(v) for v in constrained]
    count = 0
    best: tuple[float, Array, DualValue] | None = None
    warm: list[Array] = []

    def weights(theta: Array) -> Array:
        w = np.zeros(len(m.names))
        w[ia[0]] = theta[0] / m.caps2[ia[0]]
        w[ia[1]] = (1.0 - theta[0]) / m.caps2[ia[1]]
        w[ic] = theta[1:] / m.caps2[ic]
        return w

    def negative(theta: Array) -> tuple[float, Array]:
        nonlocal count, best
        count += 1
        try:
            r, K = _solve(m, weights(theta), warm[0] if warm else None)
        except (DesignError, EvaluationError, np.linalg.LinAlgError):
            return 1e30, np.zeros_like(theta)
        warm[:] = [K]
        v = r.variance / m.caps2
        g = r.cost - float(theta[1:].sum())
        if best is None or g > best[0]:
            best = (g, theta.copy(), r)
        grad = np.r_[v[ia[0]] - v[ia[1]], v[ic] - 1.0]
        return -g / scale, -grad / scale

    floors = [FORCE_MULTIPLIER_FLOOR if v in ("f1", "f2") and m.force_is_command else 0.0
              for v in constrained]
    theta0 = np.r_[0.5, np.maximum(1e-3, floors)]
    scale = 1.0
    g0, _ = negative(theta0)
    if best is None:
        raise SolverError("the output-feedback bound's inner problem fails at its start")
    scale = max(abs(g0), 1e-300)
    # L-BFGS-B ends its run at a failed inner solve in a line search (or an ill-scaled
    # step): it is restarted from the best multipliers until a run adds nothing
    message = ""
    for _ in range(RESTARTS):
        assert best is not None
        before = best[0]
        res = sopt.minimize(negative, best[1], jac=True, method="L-BFGS-B",
                            bounds=[(0.0, 1.0), *[(f, None) for f in floors]],
                            options={"maxfun": max_evaluations, "ftol": 1e-13,
                                     "gtol": 1e-10})
        message = str(res.message)
        if not best[0] > before + 1e-12 * abs(before) or count >= max_evaluations:
            break
    assert best is not None
    g, theta, r = best
    if not g > 0:
        raise SolverError(f"the output-feedback bound's dual value is {g:.3g}, not positive")
    v = r.variance / m.caps2
    x90 = {name: LAMBDA90 * math.sqrt(max(float(s2), 0.0))
           for name, s2 in zip(m.names, r.variance, strict=True)}
    achieved = math.sqrt(max(float(v[ia].max()), 0.0))
    feasible = bool(v[ic].max() <= 1.0 + CAP_TOLERANCE)
    mult = {"mu_xp1_acc": float(theta[0]),
            **{f"lambda_{name}": float(t) for name, t in zip(constrained, theta[1:],
                                                              strict=True)}}
    comfort = math.sqrt(g)
    gap = achieved / comfort - 1.0
    if feasible and gap <= GAP_TOLERANCE:
        status = f"optimal (primal-dual gap {max(gap, 0.0):.1e})"
    elif feasible:
        status = f"within {gap:.1e} of the optimum (primal-dual gap)"
    else:
        status = (f"not proven optimal: the controller at the final multipliers misses a cap "
                  f"(L-BFGS-B: {message.strip(': ') or 'stopped'}); the value is "
                  "still a valid bound (weak duality)")
    return OutputFeedbackBound(
        scenario=scenario, information=information, sample_rate=1.0 / sp.sample_time,
        delay_samples=sp.delay_samples, comfort=comfort, achieved_comfort=achieved,
        achieved_feasible=feasible, x90=x90, multipliers=mult, evaluations=count,
        status=status)
