"""Local refinement of the front: epsilon-constraint SLSQP solves over the log-weights.

A global sampler explores but does not converge: on the default scenario NSGA-II's best
comfort after 200 trials is about twice the LMI bound, while a local gradient method from one
good design gets within a few per cent of it in a second. So the last trials of a study are
refinements. Each task starts from a feasible design of the study and solves, over the ten
``log10`` weights,

    minimise  t
    subject to  every term of the task's objective <= t            (an epigraph: smooth)
                every term of every other objective <= its cap     (epsilon constraints)
                x90_i / limit_i <= 1 for every Table 3 variable

with SLSQP. Its gradients are exact where the caller gives them (:func:`run_task` does:
:func:`~halfcar_tune.study.objectives.measure_sensitivity`, from the Riccati and Lyapunov
sensitivity equations of :mod:`halfcar_tune.compute.sensitivity`), and forward differences
(11 evaluations per gradient) otherwise: where the exact routine raises or declines (a
closed loop's eigenvectors too ill-conditioned for the modal computation, a measure with
constraints of its own such as a stability margin), or where its values do not match the
measured ones. An objective has
two terms (front and rear wheel, driver and rear passenger), and two per condition on a
scenario with operating conditions, where every condition's limits are constraints too.
The tasks, in order: the best-comfort design minimises comfort under the limits alone (the
figure quoted against the LMI bound); the best-handling and best-force designs minimise their own
objective with the other two capped at their values (a design at a limit adds no
hypervolume); then a spread of front designs (farthest point first, in objectives
normalised over the front) each minimise comfort with handling and force capped at their own
values, so the refined design dominates its start; then the same spread minimising handling,
then force. A design that is itself the result of a solve of one kind is not solved again
for that kind. In penalty mode the feasible
designs, best first, minimise comfort under the limits (a multi-start).

The design a task returns is the best feasible point it evaluated (gradient points included);
it is kept only if it improves on the start. SLSQP tends to walk along an active cap or
limit from just outside it, so that its iterates are infeasible by 1e-7 to 1e-3, and the
feasible points near them used to come from the forward-difference probes; with an exact
gradient at such an iterate the solver measures one more point instead, the Gauss-Newton
step back inside the violated terms (SLSQP does not see it; it is a candidate for the best
feasible point only). Without it, 10 of the 25 refinement tasks of a 200-trial study on
``paper`` found nothing better than their start (2 with forward differences).

Counting: a task's ``evaluations`` (stored on a refined trial, and summed in a study's count
of design evaluations) is the number of distinct points measured (the start, the line
search, the iterates, the restoration steps and any finite-difference points) plus
:data:`EXACT_GRADIENT_COST` for each exact gradient. An exact gradient makes the design
again at a point already measured and solves the covariance and its sensitivity there:
measured at 1.5 to 1.8 times one evaluation on the ``paper`` scenario and 1.3 to 1.8 times
one (twelve-condition) evaluation on ``paper-robust`` (raw and Wk comfort), so it counts as
two.
:attr:`LocalResult.gradients` tells how many there were.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from optuna.distributions import BaseDistribution, FloatDistribution
from optuna.trial import FrozenTrial
from scipy.optimize import minimize

from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.errors import HalfcarError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study import objectives
from halfcar_tune.study.objectives import OBJECTIVES, MeasureSensitivity, TrialMeasures
from halfcar_tune.study.results import is_feasible, pareto_mask

__all__ = [
    "EXACT_GRADIENT_COST",
    "FD_STEP",
    "MAX_ITERATIONS",
    "LocalResult",
    "RefineTask",
    "local_solve",
    "plan_tasks",
    "refine_budget",
    "run_task",
]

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
"""SLSQP iterations of every other task (a capped one starts on the front and only moves
along it; in penalty mode the further starts of the multi-start)."""
MARGIN = 1e-7
"""The solver keeps every capped term and limit ratio this far inside (so that its answer is
feasible in the study's exact sense, not at the boundary to rounding)."""
PENALTY_FULL_STARTS = 3
"""In penalty mode, the best feasible designs solved with :data:`MAX_ITERATIONS`."""
REFINE_SHARE = 8
"""One trial in this many (at most :data:`REFINE_MAX`) is a refinement."""
REFINE_MAX = 40


def refine_budget(trials: int) -> int:
    """How many of a study's ``trials`` are refinements: ``trials // 8``, at most 40."""
    return min(REFINE_MAX, trials // REFINE_SHARE)


@dataclass(frozen=True)
class RefineTask:
    """One local solve."""

    key: str
    """Unique in the study: ``<kind>@<start trial number>``."""
    kind: str
    """The objective minimised: ``comfort``, ``handling`` or ``force``."""
    start: int
    """Number of the trial it starts from."""
    params: dict[str, float]
    """The start's weights (``w_<name>``)."""
    caps: dict[str, float] = field(default_factory=dict)
    """Upper bounds on other objectives (absent: the Table 3 limits alone)."""
    iterations: int = CAPPED_ITERATIONS
    """SLSQP iterations allowed."""


@dataclass(frozen=True)
class LocalResult:
    """The outcome of one local solve."""

    x: NDArray[np.float64] | None
    """Best feasible point (``log10`` weights), or None if none improved on the start."""
    start_value: float
    value: float
    evaluations: int
    """Distinct points measured plus :data:`EXACT_GRADIENT_COST` per exact gradient."""
    gradients: int = 0
    """Exact gradients used (the others were forward differences)."""


def _objective_vectors(trials: Sequence[FrozenTrial], mode: str,
                       feasible: Callable[[FrozenTrial], bool]
                       ) -> tuple[list[FrozenTrial], NDArray[np.float64]]:
    feas = [t for t in trials if feasible(t)]
    if mode == "pareto":
        pts = [list(t.values) for t in feas]
    else:
        pts = [[float(t.user_attrs.get("objectives", {}).get(k, math.inf)) for k in OBJECTIVES]
               for t in feas]
    return feas, np.asarray(pts, dtype=float).reshape(-1, len(OBJECTIVES))


def _spread(points: NDArray[np.float64], first: list[int]) -> list[int]:
    """Indices of ``points`` in farthest-point order, starting from ``first``."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    norm = (points - lo) / np.where(hi > lo, hi - lo, 1.0)
    chosen = list(dict.fromkeys(first))
    dist = np.full(len(points), np.inf)
    for i in chosen:
        dist = np.minimum(dist, np.linalg.norm(norm - norm[i], axis=1))
    while len(chosen) < len(points):
        i = int(np.argmax(dist))
        if dist[i] <= 0:
            break
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(norm - norm[i], axis=1))
    return chosen


def plan_tasks(trials: Sequence[FrozenTrial], mode: str, *,
               feasible: Callable[[FrozenTrial], bool] = is_feasible) -> list[RefineTask]:
    """The refinement tasks of a study, in priority order (see the module docstring).

    ``feasible`` tells the feasible trials (a caller that plans often passes a memo of
    :func:`~halfcar_tune.study.results.is_feasible`: Optuna parses a trial's constraints
    anew on every read)."""
    feas, pts = _objective_vectors(trials, mode, feasible)
    if not feas:
        return []
    tasks: list[RefineTask] = []

    def add(i: int, kind: str, caps: dict[str, float]) -> None:
        t = feas[i]
        if t.user_attrs.get("refine_kind") == kind:
            return  # a local optimum of this kind already: another solve would only creep
        first = kind == "comfort" and not caps and not tasks  # the figure against the bound
        tasks.append(RefineTask(key=f"{kind}@{t.number}", kind=kind, start=t.number,
                                params=dict(t.params), caps=caps,
                                iterations=MAX_ITERATIONS if first else CAPPED_ITERATIONS))

    if mode != "pareto":
        for i in np.argsort(pts[:, 0], kind="stable"):
            add(int(i), "comfort", {})
        # the multi-start: its best three starts get the full iterations
        return [replace(t, iterations=MAX_ITERATIONS) if k < PENALTY_FULL_STARTS else t
                for k, t in enumerate(tasks)]
    front = np.flatnonzero(pareto_mask(pts))
    fp = pts[front]
    best = [int(np.argmin(fp[:, k])) for k in range(len(OBJECTIVES))]
    for k, kind in enumerate(OBJECTIVES):
        i = int(front[best[k]])
        caps = {o: float(pts[i, j]) for j, o in enumerate(OBJECTIVES) if o != kind}
        add(i, kind, {} if kind == "comfort" else caps)
    order = [j for j in _spread(fp, best) if j not in best]
    for kind in OBJECTIVES:
        for j in order:
            i = int(front[j])
            add(i, kind, {o: float(pts[i, k]) for k, o in enumerate(OBJECTIVES) if o != kind})
    return tasks


@dataclass
class _Best:
    x: NDArray[np.float64] | None = None
    value: float = math.inf


def local_solve(measure: Callable[[NDArray[np.float64]], TrialMeasures | None],
                x0: NDArray[np.float64], bounds: Sequence[tuple[float, float]], kind: str,
                caps: dict[str, float], *, max_iterations: int = MAX_ITERATIONS,
                step: float = FD_STEP,
                measure_many: Callable[[list[NDArray[np.float64]]],
                                       list[TrialMeasures | None]] | None = None,
                jacobian: Callable[[NDArray[np.float64]], MeasureSensitivity | None]
                | None = None) -> LocalResult:
    """Minimise objective ``kind`` from ``x0`` under ``caps`` and the Table 3 limits.

    Parameters
    ----------
    measure : callable
        ``log10`` weights -> :class:`TrialMeasures`, or None where no design exists.
    x0 : array
        Start (``log10`` weights, feasible).
    bounds : sequence of (float, float)
        Box of each ``log10`` weight.
    kind : str
        The objective minimised.
    caps : dict
        Upper bounds of other objectives.
    measure_many : callable, optional
        ``measure`` of several points at once, the same numbers (to rounding): the points of
        each forward-difference gradient are then measured together.
    jacobian : callable, optional
        ``log10`` weights -> the exact derivatives of the measures' parts and constraints
        (:class:`~halfcar_tune.study.objectives.MeasureSensitivity`), or None (or raising
        :class:`~halfcar_tune.errors.HalfcarError`) where it has none: used instead of
        forward differences where it gives the same constraints as ``measure`` with the
        same values (to :data:`EXACT_VALUE_TOL`).

    Every entry of the measures' ``constraints`` is kept <= 0 (the Table 3 limits, and
    whatever else the caller adds, such as a stability margin).
    """
    cache: dict[bytes, TrialMeasures | None] = {}
    lower = np.array([b[0] for b in bounds], dtype=float)
    upper = np.array([b[1] for b in bounds], dtype=float)
    others = [k for k in OBJECTIVES if k in caps]
    best = _Best()
    gradients = 0

    def meas(x: NDArray[np.float64]) -> TrialMeasures | None:
        key = np.asarray(x, dtype=float).tobytes()
        if key not in cache:
            cache[key] = measure(x)
        return cache[key]

    def terms(x: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """[objective terms, capped terms - cap, limit ratios - 1]: feasible when the last
        two groups are <= 0."""
        m = meas(x)
        if m is None:
            return None
        capped = [v - caps[o] for o in others for v in m.parts[o]]
        k = len(m.parts[kind])
        out = np.array([*m.parts[kind], *capped, *m.constraints.values()])
        if np.all(out[k:] <= 0) and max(m.parts[kind]) < best.value:
            best.x, best.value = np.array(x, dtype=float), max(m.parts[kind])
        return out

    def con(z: NDArray[np.float64]) -> NDArray[np.float64]:
        v = terms(z[:-1])
        if v is None:
            return np.full(n_con, -1e3)
        return np.concatenate([z[-1] - v[:n_obj], -MARGIN - v[n_obj:]])

    def exact(x: NDArray[np.float64], v0: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The exact Jacobian of :func:`terms` at ``x``, or None (then: forward differences)."""
        nonlocal gradients
        assert jacobian is not None
        m = meas(x)
        try:
            s = jacobian(x)
        except (HalfcarError, np.linalg.LinAlgError):
            return None
        if s is None or m is None or list(s.constraints) != list(m.constraints):
            return None
        values = np.array([*s.parts[kind], *[v - caps[o] for o in others for v in s.parts[o]],
                           *s.constraints.values()])
        J = np.vstack([s.parts_jacobian[kind], *[s.parts_jacobian[o] for o in others],
                       s.constraints_jacobian])
        if (values.shape != v0.shape or J.shape != (v0.size, x.size)
                or not np.all(np.abs(values - v0) <= EXACT_VALUE_TOL * (1.0 + np.abs(v0)))
                or not np.isfinite(J).all()):
            return None
        gradients += 1
        return J

    def restore(x: NDArray[np.float64], g: NDArray[np.float64], G: NDArray[np.float64]
                ) -> None:
        """At an iterate that violates a cap or a limit, measure the Gauss-Newton step back
        onto them: the least-norm ``dx`` with ``g_A + G_A dx = -2 MARGIN`` over the terms
        ``A`` at or beyond ``-MARGIN`` (a candidate for the best feasible point, which SLSQP,
        walking along the boundary from outside, often never evaluates; forward differences
        had such points among their probes)."""
        if not np.any(g > 0):
            return
        active = g > -MARGIN
        dx = np.linalg.lstsq(G[active], -(g[active] + 2 * MARGIN), rcond=None)[0]
        if np.all(np.isfinite(dx)):
            terms(np.clip(x + dx, lower, upper))

    def con_jac(z: NDArray[np.float64]) -> NDArray[np.float64]:
        x = z[:-1]
        v0 = terms(x)
        jac = np.zeros((n_con, x.size + 1))
        jac[:n_obj, -1] = 1.0
        if v0 is None:
            return jac
        if jacobian is not None:
            J = exact(x, v0)
            if J is not None:
                jac[:, :-1] = -J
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
        return jac

    v0 = terms(np.asarray(x0, dtype=float))
    if v0 is None:
        return LocalResult(None, math.nan, math.nan, len(cache))
    n_con = v0.size
    m0 = meas(np.asarray(x0, dtype=float))
    assert m0 is not None
    n_obj = len(m0.parts[kind])  # two terms, or two per condition of a robust scenario
    start = float(max(v0[:n_obj]))
    best.x, best.value = None, start
    z0 = np.append(np.asarray(x0, dtype=float), start)
    e_t = np.zeros(z0.size)
    e_t[-1] = 1.0
    minimize(lambda z: z[-1], z0, jac=lambda z: e_t, method="SLSQP",
             bounds=[*bounds, (0.0, None)],
             constraints=[{"type": "ineq", "fun": con, "jac": con_jac}],
             options={"maxiter": max_iterations, "ftol": 1e-9})
    return LocalResult(best.x, start, best.value, len(cache) + EXACT_GRADIENT_COST * gradients,
                       gradients)


def run_task(plant: Plant, method: str, comfort: str, task: RefineTask,
             distributions: dict[str, BaseDistribution], *, exact: bool = True
             ) -> tuple[dict[str, float] | None, int]:
    """Solve ``task``; return the improved weights (``w_<name>``, None if none) and the
    evaluations spent (counted as in the module docstring). ``exact``: exact gradients
    (default), else forward differences throughout."""
    names = [f"w_{n}" for n in TABLE3_VARIABLES]
    bounds = []
    for name in names:
        d = distributions[name]
        assert isinstance(d, FloatDistribution)
        bounds.append((math.log10(d.low), math.log10(d.high)))

    def weights(x: NDArray[np.float64]) -> Weights:
        return Weights(**{n: float(10.0 ** v) for n, v in zip(TABLE3_VARIABLES, x, strict=True)})

    def measure(x: NDArray[np.float64]) -> TrialMeasures | None:
        try:
            return objectives.measure(plant, method, weights(x), comfort=comfort)
        except HalfcarError:
            return None

    def measure_many(xs: list[NDArray[np.float64]]) -> list[TrialMeasures | None]:
        return objectives.measure_many(plant, method, [weights(x) for x in xs],
                                       comfort=comfort)

    def jacobian(x: NDArray[np.float64]) -> MeasureSensitivity:
        return objectives.measure_sensitivity(plant, method, weights(x), comfort=comfort)

    x0 = np.array([math.log10(task.params[n]) for n in names])
    r = local_solve(measure, x0, bounds, task.kind, task.caps, max_iterations=task.iterations,
                    measure_many=measure_many, jacobian=jacobian if exact else None)
    if r.x is None:
        return None, r.evaluations
    params = {}
    for name, v in zip(names, r.x, strict=True):
        d = distributions[name]
        assert isinstance(d, FloatDistribution)
        params[name] = float(min(max(10.0 ** v, d.low), d.high))
    return params, r.evaluations
