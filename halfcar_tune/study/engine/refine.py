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
:func:`~halfcar_tune.study.problem.objectives.measure_sensitivity`, from the Riccati and Lyapunov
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

from halfcar_tune.compute.design import Design
from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.errors import HalfcarError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.problem.config import SCENARIO_WEIGHTS
from halfcar_tune.study.problem.design_spec import is_gain_trial
from halfcar_tune.study.problem.front import is_feasible, pareto_mask
from halfcar_tune.study.problem.local_solve import (
    CAPPED_ITERATIONS,
    GAIN,
    HV_ITERATIONS,
    HYPERVOLUME,
    MAX_ITERATIONS,
    local_solve,
)
from halfcar_tune.study.problem.objectives import OBJECTIVES, MeasureSensitivity, TrialMeasures

__all__ = [
    "HYPERVOLUME",
    "LQG_REFINE_MAX",
    "SCREENED",
    "STATE_GAIN_STARTS",
    "RefineTask",
    "plan_tasks",
    "refine_budget",
    "run_task",
    "scenario_weights_trial",
]

PENALTY_FULL_STARTS = 3
"""In penalty mode, the best feasible designs solved with :data:`MAX_ITERATIONS`."""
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
    starts: tuple[dict[str, float], ...] = ()
    """Of the screened gain task (:data:`SCREENED`; its :attr:`start` is -1, no trial): the
    weight sets (``w_<name>``) of its random starts."""

    @property
    def front(self) -> tuple[tuple[float, ...], ...]:
        """The front whose hypervolume the new design adds to: :attr:`whole_front` without
        the start."""
        k = self.start_index
        return self.whole_front[:k] + self.whole_front[k + 1:] if k >= 0 else self.whole_front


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
               gain: bool = False, gain_starts: int = 1,
               scenario_trial: FrozenTrial | None = None,
               screen: tuple[dict[str, float], ...] = ()) -> list[RefineTask]:
    """The refinement tasks of a study, in priority order (see the module docstring).

    ``feasible`` tells the feasible trials (a caller that plans often passes a memo of
    :func:`~halfcar_tune.study.problem.front.is_feasible`: Optuna parses a trial's constraints
    anew on every read). ``gain``: plan the :data:`GAIN` task too (a state feedback's gain,
    or an LQG study's regulator gain): once the weights' comfort solve has a result, from
    the best such result, while the study holds fewer than ``gain_starts`` gain designs (a
    gain design is the start of no task: its parameters are its start's weights); with
    ``gain_starts`` 2 (a state feedback's study: :data:`STATE_GAIN_STARTS`), a second gain
    task from the scenario's own weights (the warm start's first trial, ``scenario_trial``
    where ``trials`` is a front that need not hold it). Where no design is feasible (limits
    that no ten weights meet, such as the recommended static-load limits on ``paper``), the
    gain task starts from the design nearest feasibility instead (:func:`_rescue`),
    whatever ``trials`` holds. ``screen``: the random weight sets of the screened gain task
    (:data:`SCREENED`, a state feedback's), planned first where no design is feasible and
    after the other gain tasks otherwise."""
    feas, pts = _objective_vectors(trials, mode, feasible)
    screened = [_screened_task(screen)] if gain and screen else []
    if gain and all(is_gain_trial(t) for t in feas):
        return screened + _rescue(trials)
    if not feas:
        return []
    tasks: list[RefineTask] = []
    started = sum(_started_gain(t) for t in trials)

    def add_gain() -> None:
        if not gain or started >= gain_starts:
            tasks.extend(screened)
            return  # at most gain_starts gain designs per study
        starts = [i for i, t in enumerate(feas) if t.user_attrs.get("refine_kind") == "comfort"]
        if starts:  # after the weights' comfort solve: from its result
            t = feas[min(starts, key=lambda i: (pts[i, 0], i))]
            tasks.append(RefineTask(key=f"{GAIN}@{t.number}", kind=GAIN, start=t.number,
                                    params=dict(t.params)))
        elif not started:
            return  # (the comfort solve's result may since be dominated by its gain design)
        own = scenario_trial or scenario_weights_trial(trials)
        if gain_starts > 1 and own is not None and own.state == TrialState.COMPLETE and not (
                starts and own.number == t.number):  # then from the scenario's own weights
            tasks.append(RefineTask(key=f"{GAIN}@{own.number}", kind=GAIN, start=own.number,
                                    params=dict(own.params)))
        tasks.extend(screened)  # last, the random starts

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


SCREENED = f"{GAIN}@random"
"""Key of the screened gain task: a multi-start from random weight sets of the central box
(:func:`~halfcar_tune.study.engine.gain_refine.run_screened_gain_task`), one per study; its
design has no start trial (no ``refined_from``), its parameters are the weights of the start
it kept."""


def _screened_task(screen: tuple[dict[str, float], ...]) -> RefineTask:
    return RefineTask(key=SCREENED, kind=GAIN, start=-1, params={}, starts=screen)


def _started_gain(t: FrozenTrial) -> bool:
    """Whether ``t`` is a gain design from a start trial (the screened task's has none)."""
    return is_gain_trial(t) and t.user_attrs.get("refine_key") != SCREENED


def scenario_weights_trial(trials: Sequence[FrozenTrial]) -> FrozenTrial | None:
    """The trial of the scenario's own weights (the warm start's first), if ``trials`` holds
    it: the second start of a state feedback's gain tasks."""
    return next((t for t in trials if t.user_attrs.get("warm_start") == SCENARIO_WEIGHTS),
                None)


STATE_GAIN_STARTS = 2
"""Gain tasks of a state feedback's study with feasible weights: from the weights' best
comfort solve and from the scenario's own weights. The gain's landscape has many local
optima; measured on ``paper`` (seed 0, the main job's study, one round each): from the
best comfort solve 0.1754, from the Table 5 trial 0.1670, each some 12-20 s of CPU (an LQG
study's task costs minutes: it keeps one)."""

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
    from halfcar_tune.study.problem.robustness_terms import is_robust_constraint

    if sum(_started_gain(t) for t in trials) >= GAIN_RESCUES:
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


def run_task(plant: Plant, method: str, comfort: str, task: RefineTask,
             distributions: dict[str, BaseDistribution], *, exact: bool = True,
             controller: str = "state") -> tuple[dict[str, float] | None, int]:
    """Solve ``task``; return the improved weights (``w_<name>``, None if none) and the
    evaluations spent (counted as in the module docstring). ``exact``: exact gradients
    (default), else forward differences throughout. ``controller``: the design measured
    (:data:`~halfcar_tune.study.problem.objectives.CONTROLLERS`); ``lqg`` has no exact
    gradients: forward differences throughout, with ``exact`` those of
    :func:`~halfcar_tune.study.problem.objectives.measure_lqg_sensitivity` (the perturbed
    loops' disk margin at the point's dips alone), else of the full measure."""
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
                m = objectives.measure(plant, method, weights(x), comfort=comfort,
                                       controller=controller)
                if len(measured) > 64:
                    measured.clear()
                measured[x.tobytes()] = m
                return m
            d = designs[x.tobytes()] = objectives.design(plant, method, weights(x))
            return objectives.measure_design(plant, d, comfort=comfort)
        except HalfcarError:
            return None

    def measure_many(xs: list[NDArray[np.float64]]) -> list[TrialMeasures | None]:
        return objectives.measure_many(plant, method, [weights(x) for x in xs],
                                       comfort=comfort, controller=controller)

    measured: dict[bytes, TrialMeasures] = {}
    """The LQG measures of the points measured one by one (their disk margin's dips start
    the next gradient)."""

    def jacobian(x: NDArray[np.float64]) -> MeasureSensitivity:
        if controller == "lqg":
            return objectives.measure_lqg_sensitivity(plant, method, weights(x),
                                                      comfort=comfort,
                                                      base=measured.get(x.tobytes()))
        return objectives.measure_sensitivity(plant, method, weights(x), comfort=comfort,
                                              design=designs.get(x.tobytes()))

    x0 = np.array([math.log10(task.params[n]) for n in names])
    r = local_solve(measure, x0, bounds, task.kind, task.caps, max_iterations=task.iterations,
                    measure_many=measure_many,
                    jacobian=jacobian if exact and controller in ("state", "lqg") else None,
                    front=np.array(task.front, dtype=float).reshape(-1, len(OBJECTIVES)))
    if r.x is None:
        return None, r.evaluations
    params = {}
    for name, v in zip(names, r.x, strict=True):
        d = distributions[name]
        assert isinstance(d, FloatDistribution)
        params[name] = float(min(max(10.0 ** v, d.low), d.high))
    return params, r.evaluations
