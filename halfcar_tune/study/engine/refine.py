"""Local refinement of the front: SLSQP solves over the log-weights (comfort, then hypervolume).

A global sampler explores but does not converge: on the default scenario NSGA-II's best
comfort after 200 trials is about twice the LMI bound, while a local gradient method from one
good design gets within a few per cent of it in a second. So the last trials of a study are
refinements. Each task starts from a feasible design of the study and solves, over the ten
``log10`` weights,

    minimise  t
    subject to  every term of the task's objective <= t            (an epigraph: smooth)
                x90_i / limit_i <= 1 for every Table 3 variable

(:func:`local_solve` also takes caps on the other objectives, epsilon constraints; the
planned tasks use none)

with SLSQP. Its gradients are exact where the caller gives them (:func:`run_task` does:
:func:`~halfcar_tune.study.engine.objectives.measure_sensitivity`, from the Riccati and Lyapunov
sensitivity equations of :mod:`halfcar_tune.compute.sensitivity`), and forward differences
(11 evaluations per gradient) otherwise: where the exact routine raises or declines (a
closed loop's eigenvectors too ill-conditioned for the modal computation, a measure with
constraints of its own such as a stability margin), or where its values do not match the
measured ones. An objective has
two terms (front and rear wheel, driver and rear passenger), and two per condition on a
scenario with operating conditions, where every condition's limits are constraints too.

The tasks, in order:

1. the best-comfort design minimises comfort under the limits alone (the figure quoted
   against the LMI bound);
2. then every other task maximises the hypervolume (reference point (1, 1, 1)) that its
   design adds to the study's feasible front without its start: over ``z = (x, t)`` with
   ``t`` the three objectives' epigraph bounds, maximise the volume the point ``t`` adds,
   subject to every term <= its bound and the limits. Its starts: the best-force and the
   best-handling designs, then a spread of front designs in farthest-point order (in
   objectives normalised over the front) away from the extremes and from every refined
   design, so that each solve improves the front where no solve has been. Such a design
   need not dominate its start; it adds more to the front than its start does.

A design that is itself the result of a solve of one kind is not solved again for that kind.
Measured on the default scenario (200 trials, seeds 0 to 4, against the 20,000-evaluation
NSGA-II reference of ``make bench``): the hypervolume tasks raised the front's hypervolume
from 0.873-0.915 of the reference (epsilon-constraint solves: comfort, handling or force
minimised with the other two capped at the start's values) to the figures in the README.
In penalty mode the feasible designs, best first, minimise comfort under the limits (a
multi-start).

The design a task returns is the best feasible point it evaluated (gradient points included);
it is kept only if it improves on the start. SLSQP tends to walk along an active cap or
limit from just outside it, so that its iterates are infeasible by 1e-7 to 1e-3, and the
feasible points near them came, if at all, from the forward-difference probes; at such an
iterate the solver measures one more point, the Gauss-Newton step back inside the violated
terms (SLSQP does not see it; it is a candidate for the best feasible point only), with
either gradient. Without it, 10 of the 25 refinement tasks of a 200-trial study on
``paper`` found nothing better than their start with exact gradients (2 with forward
differences), and the direct-gain solve on ``paper-robust`` (121 constraints, forward
differences) never left its start.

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
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from optuna.distributions import BaseDistribution, FloatDistribution
from optuna.trial import FrozenTrial, TrialState
from scipy.optimize import minimize

from halfcar_tune.compute.design import Design
from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.errors import HalfcarError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.engine import objectives
from halfcar_tune.study.engine.design_spec import is_gain_trial
from halfcar_tune.study.engine.front import hypervolume, is_feasible, pareto_mask
from halfcar_tune.study.engine.objectives import OBJECTIVES, MeasureSensitivity, TrialMeasures

__all__ = [
    "EXACT_GRADIENT_COST",
    "FD_STEP",
    "HYPERVOLUME",
    "LQG_REFINE_MAX",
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
"""SLSQP iterations of a task's default, and of the further starts of penalty mode's
multi-start (beyond :data:`PENALTY_FULL_STARTS`)."""
HV_ITERATIONS = 25
"""SLSQP iterations of a ``hypervolume`` task."""
MARGIN = 1e-7
"""The solver keeps every capped term and limit ratio this far inside (so that its answer is
feasible in the study's exact sense, not at the boundary to rounding)."""
PENALTY_FULL_STARTS = 3
"""In penalty mode, the best feasible designs solved with :data:`MAX_ITERATIONS`."""
HYPERVOLUME = "hypervolume"
"""The kind of a task that maximises the hypervolume its design adds to the front."""
GAIN = "gain"
"""The kind of a task that minimises comfort over the gain itself
(:mod:`~halfcar_tune.study.engine.gain_refine`), and of its trials."""
REFINE_SHARE = 2
"""One trial in this many (at most :data:`REFINE_MAX`) is a refinement. Measured on the
default scenario, 200 trials, seeds 0 to 4 (hypervolume over the 20,000-evaluation NSGA-II
reference of ``make bench``, wall time of the run): one in eight (25 solves of 50 iterations)
0.970-0.981 in 3.0-3.8 s; one in two (100 solves of 25 iterations) 1.002-1.012 in 5.6-7.4 s
(of 20 iterations: 1.0005-1.009; of 30: 1.008-1.012 in 6.7-8.4 s)."""
REFINE_MAX = 100


LQG_REFINE_MAX = 10
"""At most this many refinements in a study of the sampled LQG controller: it has no exact
gradients (forward differences, 11 evaluations per gradient) and one evaluation costs some
30 times a state-feedback one, so that a task costs about 300 evaluations, 2 to 3 s. Ten
tasks (the best-comfort solve and nine hypervolume solves) keep a 200-trial ``paper-sensors``
run within 3 x the state-feedback main job's wall time (README, issue 19)."""


def refine_budget(trials: int, controller: str = "state") -> int:
    """How many of a study's ``trials`` are refinements: ``trials // 2``, at most 100 (at
    most :data:`LQG_REFINE_MAX` for ``controller="lqg"``)."""
    cap = LQG_REFINE_MAX if controller == "lqg" else REFINE_MAX
    return min(cap, trials // REFINE_SHARE)


@dataclass(frozen=True)
class RefineTask:
    """One local solve."""

    key: str
    """Unique in the study: ``<kind>@<start trial number>``."""
    kind: str
    """The objective minimised: ``comfort``, ``handling`` or ``force``; or ``hypervolume``:
    the front's hypervolume maximised (see :func:`local_solve`)."""
    start: int
    """Number of the trial it starts from."""
    params: dict[str, float]
    """The start's weights (``w_<name>``)."""
    caps: dict[str, float] = field(default_factory=dict)
    """Upper bounds on other objectives (absent: the Table 3 limits alone)."""
    iterations: int = CAPPED_ITERATIONS
    """SLSQP iterations allowed."""
    whole_front: tuple[tuple[float, ...], ...] = ()
    """Of a ``hypervolume`` task: the study's feasible front (objective vectors; one tuple
    shared by every task of a plan)."""
    start_index: int = -1
    """The start's row in :attr:`whole_front`."""

    @property
    def front(self) -> tuple[tuple[float, ...], ...]:
        """The front whose hypervolume the new design adds to: :attr:`whole_front` without
        the start."""
        k = self.start_index
        return self.whole_front[:k] + self.whole_front[k + 1:] if k >= 0 else self.whole_front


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
               feasible: Callable[[FrozenTrial], bool] = is_feasible,
               gain: bool = False) -> list[RefineTask]:
    """The refinement tasks of a study, in priority order (see the module docstring).

    ``feasible`` tells the feasible trials (a caller that plans often passes a memo of
    :func:`~halfcar_tune.study.engine.front.is_feasible`: Optuna parses a trial's constraints
    anew on every read). ``gain``: plan the :data:`GAIN` task too (state feedback only):
    once the weights' comfort solve has a result, from the best such result, while the study
    holds no gain design (a gain design is the start of no task: its parameters are its
    start's weights). Where no design is feasible (limits that no ten weights meet, such as
    the recommended static-load limits on ``paper``), the gain task starts from the design
    nearest feasibility instead (:func:`_rescue`), whatever ``trials`` holds."""
    feas, pts = _objective_vectors(trials, mode, feasible)
    if gain and all(is_gain_trial(t) for t in feas):
        return _rescue(trials)
    if not feas:
        return []
    tasks: list[RefineTask] = []

    def add_gain() -> None:
        if not gain or any(is_gain_trial(t) for t in trials):
            return  # one gain design per study
        starts = [i for i, t in enumerate(feas) if t.user_attrs.get("refine_kind") == "comfort"]
        if not starts:
            return  # after the weights' comfort solve: from its result
        t = feas[min(starts, key=lambda i: (pts[i, 0], i))]
        tasks.append(RefineTask(key=f"{GAIN}@{t.number}", kind=GAIN, start=t.number,
                                params=dict(t.params)))

    def add_comfort(i: int, iterations: int) -> None:
        t = feas[i]
        if t.user_attrs.get("refine_kind") == "comfort" or is_gain_trial(t):
            return  # a local optimum of comfort already: another solve would only creep
        tasks.append(RefineTask(key=f"comfort@{t.number}", kind="comfort", start=t.number,
                                params=dict(t.params), iterations=iterations))

    if mode != "pareto":
        # the multi-start: its best three starts get the full iterations
        for k, i in enumerate(np.argsort(pts[:, 0], kind="stable")):
            add_comfort(int(i), MAX_ITERATIONS if len(tasks) < PENALTY_FULL_STARTS
                        else CAPPED_ITERATIONS)
            if k == 0:
                add_gain()
        return tasks
    front = np.flatnonzero(pareto_mask(pts))
    fp = pts[front]
    best = [int(np.argmin(fp[:, k])) for k in range(len(OBJECTIVES))]
    whole = tuple(tuple(float(v) for v in row) for row in fp)

    def add_hv(j: int, again: bool = False) -> None:
        t = feas[int(front[j])]
        if is_gain_trial(t):
            return  # its parameters are its start's, not its own
        if t.user_attrs.get("refine_kind") == HYPERVOLUME and not again:
            return
        tasks.append(RefineTask(key=f"{HYPERVOLUME}@{t.number}", kind=HYPERVOLUME,
                                start=t.number, params=dict(t.params), whole_front=whole,
                                start_index=j, iterations=HV_ITERATIONS))

    add_comfort(int(front[best[0]]), MAX_ITERATIONS)  # the figure against the bound
    add_gain()
    for j in best[:0:-1]:  # the best force and the best handling designs
        add_hv(j)
    # then starts far from the extremes and from every refined design so far: each solve
    # improves the front where no solve has been
    done = [j for j in range(len(front)) if "refine_kind" in feas[int(front[j])].user_attrs]
    seeds = best + done
    for j in _spread(fp, seeds):
        if j not in seeds:
            add_hv(j)
    # last, once every other front design has been a start, the refined designs again (the
    # front around them has changed since their solve)
    for j in done:
        add_hv(j, again=True)
    return tasks


GAIN_RESCUES = 3
"""Where no ten weights meet the limits, at most this many gain tasks, from as many starts
(:func:`_rescue`)."""


def _rescue(trials: Sequence[FrozenTrial]) -> list[RefineTask]:
    """The gain tasks of a study whose feasible designs, if any, are all gain designs (the
    limits no ten weights meet, such as the recommended static-load limits on ``paper``):
    from the complete Bryson trials nearest feasibility, at most :data:`GAIN_RESCUES` gain
    designs in all. Nearest: the least squared violation of the limits other than the
    ``[robustness]`` ones (those that the weights cannot meet and the gain solve can), then
    the least comfort."""
    from halfcar_tune.study.engine.robustness_terms import is_robust_constraint

    if sum(is_gain_trial(t) for t in trials) >= GAIN_RESCUES:
        return []
    done = [t for t in trials if t.state == TrialState.COMPLETE and t.constraints
            and t.values and not is_gain_trial(t)]

    def nearest(t: FrozenTrial) -> tuple[float, float, int]:
        other = sum(max(0.0, float(c)) ** 2 for name, c in t.constraints.items()
                    if not is_robust_constraint(name))
        return other, float(t.values[0]), t.number

    return [RefineTask(key=f"{GAIN}@{t.number}", kind=GAIN, start=t.number,
                       params=dict(t.params))
            for t in sorted(done, key=nearest)[:GAIN_RESCUES]]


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
        (:class:`~halfcar_tune.study.engine.objectives.MeasureSensitivity`), or None (or raising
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
        nonlocal gradients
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
    return LocalResult(best.x, start, best.value, len(cache) + EXACT_GRADIENT_COST * gradients,
                       gradients)


def run_task(plant: Plant, method: str, comfort: str, task: RefineTask,
             distributions: dict[str, BaseDistribution], *, exact: bool = True,
             controller: str = "state") -> tuple[dict[str, float] | None, int]:
    """Solve ``task``; return the improved weights (``w_<name>``, None if none) and the
    evaluations spent (counted as in the module docstring). ``exact``: exact gradients
    (default), else forward differences throughout. ``controller``: the design measured
    (:data:`~halfcar_tune.study.engine.objectives.CONTROLLERS`); ``lqg`` has no exact
    gradients (forward differences throughout)."""
    names = [f"w_{n}" for n in TABLE3_VARIABLES]
    bounds = []
    for name in names:
        d = distributions[name]
        assert isinstance(d, FloatDistribution)
        bounds.append((math.log10(d.low), math.log10(d.high)))

    def weights(x: NDArray[np.float64]) -> Weights:
        return Weights(**{n: float(10.0 ** v) for n, v in zip(TABLE3_VARIABLES, x, strict=True)})

    designs: dict[bytes, Design] = {}
    """The designs of the points measured one by one (not the gradients' batches), which
    the exact gradient at the same point uses again."""

    def measure(x: NDArray[np.float64]) -> TrialMeasures | None:
        try:
            if controller != "state":
                return objectives.measure(plant, method, weights(x), comfort=comfort,
                                          controller=controller)
            d = designs[x.tobytes()] = objectives.design(plant, method, weights(x))
            return objectives.measure_design(plant, d, comfort=comfort)
        except HalfcarError:
            return None

    def measure_many(xs: list[NDArray[np.float64]]) -> list[TrialMeasures | None]:
        return objectives.measure_many(plant, method, [weights(x) for x in xs],
                                       comfort=comfort, controller=controller)

    def jacobian(x: NDArray[np.float64]) -> MeasureSensitivity:
        return objectives.measure_sensitivity(plant, method, weights(x), comfort=comfort,
                                              design=designs.get(x.tobytes()))

    x0 = np.array([math.log10(task.params[n]) for n in names])
    r = local_solve(measure, x0, bounds, task.kind, task.caps, max_iterations=task.iterations,
                    measure_many=measure_many,
                    jacobian=jacobian if exact and controller == "state" else None,
                    front=np.array(task.front, dtype=float).reshape(-1, len(OBJECTIVES)))
    if r.x is None:
        return None, r.evaluations
    params = {}
    for name, v in zip(names, r.x, strict=True):
        d = distributions[name]
        assert isinstance(d, FloatDistribution)
        params[name] = float(min(max(10.0 ** v, d.low), d.high))
    return params, r.evaluations
