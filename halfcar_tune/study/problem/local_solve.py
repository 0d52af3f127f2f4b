"""The local solve over a design's coordinates: SLSQP on the epigraph of an objective under the
limits, with exact or forward-difference gradients, and the step back inside an active limit.

The search's refinement tasks (:mod:`halfcar_tune.study.engine.refine`), the gain solve
(:mod:`halfcar_tune.study.problem.gain_solve`) and the yardsticks' direct rung solve with it:
it knows the problem (a point's measures, its terms and limits), not the study. The
formulation, the restoration step and the counting of evaluations are in the docstring of
:mod:`halfcar_tune.study.engine.refine`, whose tasks are its main user.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from halfcar_tune.errors import HalfcarError
from halfcar_tune.study.problem.front import hypervolume
from halfcar_tune.study.problem.objectives import OBJECTIVES, MeasureSensitivity, TrialMeasures

__all__ = ["CAPPED_ITERATIONS", "EXACT_GRADIENT_COST", "EXACT_VALUE_TOL", "FD_STEP", "GAIN",
           "HV_ITERATIONS", "HYPERVOLUME", "MARGIN", "MAX_ITERATIONS", "LocalResult",
           "local_solve"]

FD_STEP = 1e-4
"""Forward-difference step in ``log10`` weight (a relative step of 2.3e-4)."""
EXACT_GRADIENT_COST = 2
"""Design evaluations one exact gradient is counted as (see the module docstring)."""
EXACT_VALUE_TOL = 1e-7
"""An exact gradient is used only if its values agree with the measured ones to this
(relative to one; the parts and constraints are of order one): else it belongs to another
computation than the measure's (a measure with other terms) and finite differences are
used."""
MAX_ITERATIONS = 30
"""SLSQP iterations of the first task, the best-comfort design under the limits alone (each
costs one gradient: 11 evaluations)."""
CAPPED_ITERATIONS = 12
"""SLSQP iterations of a task's default, and of the further starts of penalty mode's
multi-start (beyond :data:`PENALTY_FULL_STARTS`)."""
HV_ITERATIONS = 25
"""SLSQP iterations of a ``hypervolume`` task."""
MARGIN = 1e-7
"""The solver keeps every capped term and limit ratio this far inside (so that its answer is
feasible in the study's exact sense, not at the boundary to rounding)."""
HYPERVOLUME = "hypervolume"
"""The kind of a task that maximises the hypervolume its design adds to the front."""
GAIN = "gain"
"""The kind of a task that minimises comfort over the gain itself
(:mod:`~halfcar_tune.study.engine.gain_refine`), and of its trials."""

@dataclass(frozen=True)
class LocalResult:
    """The outcome of one local solve."""

    x: NDArray[np.float64] | None
    """Best feasible point (``log10`` weights), or None if none improved on the start."""
    start_value: float
    value: float
    evaluations: int
    """Distinct points measured plus :data:`EXACT_GRADIENT_COST` per exact gradient, plus
    the points a supplied Jacobian measured (:attr:`MeasureSensitivity.evaluations`)."""
    gradients: int = 0
    """Exact gradients used (the others were forward differences)."""


@dataclass
class _Best:
    x: NDArray[np.float64] | None = None
    value: float = math.inf


HV_STEP = 1e-7
"""Forward-difference step of the hypervolume in an objective (the objectives are O(1))."""


def _gain(front: NDArray[np.float64]) -> Callable[[NDArray[np.float64]], float]:
    """Objective vector -> the hypervolume it adds to ``front`` (reference point (1, 1, 1))."""
    base = hypervolume(front)

    memo: dict[bytes, float] = {}

    def gain(p: NDArray[np.float64]) -> float:
        key = np.asarray(p, dtype=float).tobytes()
        if key not in memo:
            memo[key] = hypervolume(np.vstack([front, p])) - base
        return memo[key]

    return gain


BISECTIONS = 6
"""Points measured on the segment back from SLSQP's last iterate (see :func:`_back_inside`)."""


def _back_inside(terms: Callable[[NDArray[np.float64]], NDArray[np.float64] | None],
                 n_obj: int, inside: NDArray[np.float64], last: NDArray[np.float64]) -> None:
    """When SLSQP's last iterate ``last`` violates a cap or a limit (it converges from
    outside, and a limit that is a maximum over modes or frequencies, such as the least
    damping or the disk margin, is not smooth), measure the segment from the best feasible
    point ``inside`` towards it by bisection (:data:`BISECTIONS` points): the feasible
    points nearest ``last`` are candidates for the best feasible point, as every point
    :func:`local_solve` measures."""
    v = terms(last)
    if v is None or np.all(v[n_obj:] <= 0) or np.array_equal(inside, last):
        return
    lo, hi = 0.0, 1.0
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        v = terms(inside + mid * (last - inside))
        if v is not None and np.all(v[n_obj:] <= 0):
            lo = mid
        else:
            hi = mid


def local_solve(measure: Callable[[NDArray[np.float64]], TrialMeasures | None],
                x0: NDArray[np.float64], bounds: Sequence[tuple[float, float]], kind: str,
                caps: dict[str, float], *, max_iterations: int = MAX_ITERATIONS,
                step: float = FD_STEP,
                measure_many: Callable[[list[NDArray[np.float64]]],
                                       list[TrialMeasures | None]] | None = None,
                jacobian: Callable[[NDArray[np.float64]], MeasureSensitivity | None]
                | None = None,
                front: NDArray[np.float64] | None = None,
                margin: float = MARGIN) -> LocalResult:
    """Minimise objective ``kind`` from ``x0`` under ``caps`` and the Table 3 limits, or
    maximise the hypervolume a design adds to ``front``.

    Parameters
    ----------
    measure : callable
        ``log10`` weights -> :class:`TrialMeasures`, or None where no design exists.
    x0 : array
        Start (``log10`` weights, feasible).
    bounds : sequence of (float, float)
        Box of each ``log10`` weight.
    kind : str
        The objective minimised, or ``hypervolume``.
    caps : dict
        Upper bounds of other objectives.
    measure_many : callable, optional
        ``measure`` of several points at once, the same numbers (to rounding): the points of
        each forward-difference gradient are then measured together.
    jacobian : callable, optional
        ``log10`` weights -> the exact derivatives of the measures' parts and constraints
        (:class:`~halfcar_tune.study.problem.objectives.MeasureSensitivity`), or None (or raising
        :class:`~halfcar_tune.errors.HalfcarError`) where it has none: used instead of
        forward differences where it gives the same constraints as ``measure`` with the
        same values (to :data:`EXACT_VALUE_TOL`).
    front : array, optional
        Of a ``hypervolume`` solve: objective vectors (rows; comfort, handling, force).
    margin : float
        How far inside its cap or limit the solver keeps every capped term and constraint
        (:data:`MARGIN` by default; a larger one for a solve whose iterates would otherwise
        end just outside a limit that is not smooth, see :func:`run_gain_task`).

    Every entry of the measures' ``constraints`` is kept <= 0 (the Table 3 limits, and
    whatever else the caller adds, such as a stability margin).

    The solve is over ``z = (x, t)``, with one epigraph variable ``t`` per objective
    solved for, every term of which is kept <= its ``t``: minimise ``t`` for one objective;
    for ``hypervolume``, maximise the hypervolume that the point ``t`` (the three
    objectives' bounds) adds to ``front``, a smooth function of ``t`` almost everywhere,
    whose gradient is taken by forward differences in ``t`` (cheap: no design).
    """
    cache: dict[bytes, TrialMeasures | None] = {}
    lower = np.array([b[0] for b in bounds], dtype=float)
    upper = np.array([b[1] for b in bounds], dtype=float)
    objs = list(OBJECTIVES) if kind == HYPERVOLUME else [kind]
    others = [k for k in OBJECTIVES if k in caps and k not in objs]
    gain = _gain(np.asarray(front if front is not None else np.zeros((0, len(OBJECTIVES))),
                            dtype=float).reshape(-1, len(OBJECTIVES)))
    best = _Best()
    gradients = 0
    jacobian_points = 0
    """Points a supplied Jacobian measured (its forward differences), counted as evaluations."""

    def meas(x: NDArray[np.float64]) -> TrialMeasures | None:
        key = np.asarray(x, dtype=float).tobytes()
        if key not in cache:
            cache[key] = measure(x)
        return cache[key]

    def score(m: TrialMeasures) -> float:
        """What the solve minimises, of a measured design."""
        if kind == HYPERVOLUME:
            return -gain(np.array([max(m.parts[o]) for o in objs]))
        return max(m.parts[kind])

    def terms(x: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """[objective terms, capped terms - cap, limit ratios - 1]: feasible when the last
        two groups are <= 0."""
        m = meas(x)
        if m is None:
            return None
        capped = [v - caps[o] for o in others for v in m.parts[o]]
        out = np.array([*(v for o in objs for v in m.parts[o]), *capped,
                        *m.constraints.values()])
        if np.all(out[n_obj:] <= 0):
            value = score(m)
            if value < best.value:
                best.x, best.value = np.array(x, dtype=float), value
        return out

    def con(z: NDArray[np.float64]) -> NDArray[np.float64]:
        v = terms(z[:n_x])
        if v is None:
            return np.full(n_con, -1e3)
        return np.concatenate([z[n_x:][owner] - v[:n_obj], -margin - v[n_obj:]])

    def exact(x: NDArray[np.float64], v0: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The exact Jacobian of :func:`terms` at ``x``, or None (then: forward differences)."""
        nonlocal gradients, jacobian_points
        assert jacobian is not None
        m = meas(x)
        try:
            s = jacobian(x)
        except (HalfcarError, np.linalg.LinAlgError):
            return None
        if s is None or m is None or list(s.constraints) != list(m.constraints):
            return None
        values = np.array([*(v for o in objs for v in s.parts[o]),
                           *[v - caps[o] for o in others for v in s.parts[o]],
                           *s.constraints.values()])
        J = np.vstack([*[s.parts_jacobian[o] for o in objs],
                       *[s.parts_jacobian[o] for o in others], s.constraints_jacobian])
        if (values.shape != v0.shape or J.shape != (v0.size, x.size)
                or not np.all(np.abs(values - v0) <= EXACT_VALUE_TOL * (1.0 + np.abs(v0)))
                or not np.isfinite(J).all()):
            return None
        gradients += 1
        jacobian_points += s.evaluations
        return J

    def restore(x: NDArray[np.float64], g: NDArray[np.float64], G: NDArray[np.float64]
                ) -> None:
        """At an iterate that violates a cap or a limit, measure the Gauss-Newton step back
        onto them: the least-norm ``dx`` with ``g_A + G_A dx = -2 margin`` over the terms
        ``A`` at or beyond ``-margin`` (a candidate for the best feasible point, which SLSQP,
        walking along the boundary from outside, often never evaluates; forward differences
        had such points among their probes)."""
        if not np.any(g > 0):
            return
        active = g > -margin
        dx = np.linalg.lstsq(G[active], -(g[active] + 2 * margin), rcond=None)[0]
        if np.all(np.isfinite(dx)):
            terms(np.clip(x + dx, lower, upper))

    def con_jac(z: NDArray[np.float64]) -> NDArray[np.float64]:
        x = z[:n_x]
        v0 = terms(x)
        jac = np.zeros((n_con, z.size))
        jac[np.arange(n_obj), n_x + owner] = 1.0
        if v0 is None:
            return jac
        if jacobian is not None:
            J = exact(x, v0)
            if J is not None:
                jac[:, :n_x] = -J
                restore(x, v0[n_obj:], J[n_obj:])
                return jac
        points = []
        for i in range(x.size):
            xi = x.copy()
            xi[i] += step if xi[i] + step <= bounds[i][1] else -step
            points.append(xi)
        if measure_many is not None:  # the points not measured yet, in one batch
            new = {p.tobytes(): p for p in points if p.tobytes() not in cache}
            if new:
                cache.update(zip(new, measure_many(list(new.values())), strict=True))
        for i, xi in enumerate(points):
            vi = terms(xi)
            if vi is not None:
                d = (vi - v0) / (xi[i] - x[i])
                jac[:n_obj, i] = -d[:n_obj]
                jac[n_obj:, i] = -d[n_obj:]
        restore(x, v0[n_obj:], -jac[n_obj:, :n_x])
        return jac

    def objective(z: NDArray[np.float64]) -> float:
        return -gain(z[n_x:]) if kind == HYPERVOLUME else float(z[-1])

    def objective_grad(z: NDArray[np.float64]) -> NDArray[np.float64]:
        g = np.zeros(z.size)
        if kind != HYPERVOLUME:
            g[-1] = 1.0
            return g
        f0 = objective(z)
        for k in range(len(objs)):
            zk = z.copy()
            zk[n_x + k] -= HV_STEP  # backwards: a bound at 1 adds nothing beyond it
            g[n_x + k] = (f0 - objective(zk)) / HV_STEP
        return g

    x0 = np.asarray(x0, dtype=float)
    n_x = x0.size
    m0 = meas(x0)
    if m0 is None:
        return LocalResult(None, math.nan, math.nan, len(cache))
    # each objective term's epigraph variable: two terms, or two per condition of a robust
    # scenario, for every objective solved for
    owner = np.array([k for k, o in enumerate(objs) for _ in m0.parts[o]])
    n_obj = owner.size
    v0 = terms(x0)
    assert v0 is not None
    n_con = v0.size
    start = score(m0)
    best.x, best.value = None, start
    t0 = [max(m0.parts[o]) for o in objs]
    # SLSQP's tolerance is absolute: for the hypervolume, a millionth of what the start
    # adds (on a dense front a start adds 1e-6 of the volume, and 1e-9 would end the solve
    # at its first step)
    ftol = min(1e-9, 1e-6 * -start) if kind == HYPERVOLUME else 1e-9
    res = minimize(objective, np.append(x0, t0), jac=objective_grad, method="SLSQP",
                   bounds=[*bounds, *[(0.0, None if kind != HYPERVOLUME else 1.0)] * len(objs)],
                   constraints=[{"type": "ineq", "fun": con, "jac": con_jac}],
                   options={"maxiter": max_iterations, "ftol": ftol})
    _back_inside(terms, n_obj, x0 if best.x is None else best.x,
                 np.clip(np.asarray(res.x[:n_x], dtype=float), lower, upper))
    return LocalResult(best.x, start, best.value,
                       len(cache) + EXACT_GRADIENT_COST * gradients + jacobian_points, gradients)
