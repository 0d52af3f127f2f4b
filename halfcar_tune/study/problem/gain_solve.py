"""The gain solve: a design's 2 x 12 gain moved directly, under every limit the search holds.

The search's gain task (:mod:`halfcar_tune.study.engine.gain_refine`) and the yardsticks'
direct rung solve with it.

The ten diagonal weights of Bryson's rule cannot express the best buildable gains: on
``paper`` their refinement ends at comfort 0.3196 (a local optimum of the weights, every
start ending there), while the same limits admit gains of about half that comfort
(docs/search.md). Every stabilising gain is the LQR gain of a full weighting
(:func:`~halfcar_tune.compute.weighting.matched_weights`), so the search may move ``K``
itself and still hand the user weights. Two tasks of the refinement (``gain``, planned by
:func:`~halfcar_tune.study.engine.refine.plan_tasks` after the weights' comfort solve, from
its result and from the scenario's own weights) do:

    minimise  t   over  x (24 coordinates: K = K0 + x * scale, scale = |K0| entrywise)
    subject to  both comfort terms <= t, every constraint of the trial's measures <= 0

(the Table 3 limits, the x90 caps, damping, step and noise force, saturation and the
``[robustness]`` limits: exactly the constraints of a weight trial) by SLSQP with exact
gradients along the 24 coordinates
(:func:`~halfcar_tune.study.problem.objectives.measure_gain_sensitivity`). Two of those
limits are not smooth (the least damping is a minimum over modes, the disk margin a maximum
over frequency), and SLSQP converges from outside: its iterates end up to 1e-2 beyond them,
so that a solve kept ``1e-7`` inside found no feasible point better than its start. The
solve therefore runs in :data:`STAGES`, each keeping every constraint a margin inside (2 %,
then 0.5 %, 0.2 %, 0.05 % and 0.01 %), each starting from the best feasible point of the one
before, and each ending with a bisection back from its last iterate
(:func:`~halfcar_tune.study.problem.local_solve.local_solve`); a task runs the stages twice,
the second round from the first's gain with its entries as the new scales (``rounds``).
Measured on ``paper`` (the trial's full constraint set, disk margin 0.67, time constant 4 s
and saturated stability included; the main job, seed 0, with a disk margin whose arithmetic
differed by 3e-15 from today's, whose run ends at 0.16286): from the best comfort solve's
design 0.17538 after one round and 0.17146 after two, from Table 5 0.16707 and 0.16255,
each round some 2,500-3,200 evaluations and 20 s of CPU (a landscape of local optima: one
round from each of the eight best designs of a study ended between 0.171 and 0.180).

The trial it writes has the start's weights as its parameters (the sampler's space stays
the weights) and the gain in its attribute ``design_gain`` (``K`` [N per state unit] and the
start's force weight ``R`` [1/N^2]); every reader designs it with
:func:`~halfcar_tune.compute.weighting.gain_design`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.design import Design
from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.compute.weighting import GainSpec, gain_design
from halfcar_tune.errors import HalfcarError
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.problem.local_solve import local_solve
from halfcar_tune.study.problem.objectives import MeasureSensitivity, TrialMeasures

__all__ = ["GAIN_BOX", "LQG_FD_STEP", "LQG_STAGES", "RESTART_GAIN", "SCREEN_KEEP", "STAGES",
           "GainScreen", "GainSolve", "gain_scale", "lqg_plant_solver", "plant_solver",
           "screen_gain", "solve_gain"]

D = TypeVar("D")
"""The design type of a gain solve (a state-feedback Design, or an LQG controller)."""

STAGES: tuple[tuple[float, int], ...] = ((0.02, 150), (0.005, 60), (0.002, 40), (5e-4, 40),
                                         (1e-4, 30))
"""``(margin, SLSQP iterations)`` of each stage of a gain solve (see the module docstring)."""
RESTART_GAIN = 0.005
"""A further round of :func:`solve_gain` runs only after a round that lowered the comfort by
at least this fraction [-]."""
GAIN_BOX = 5.0
"""Each coordinate stays within +- this many times its start entry's scale (the box of the
solve)."""


def gain_scale(K0: NDArray[np.float64]) -> NDArray[np.float64]:
    """The scale of each gain coordinate, ``K = K0 + x * gain_scale(K0)``: each entry's own
    magnitude, at least 1e-3 of its row's largest (so that a zero entry can move)."""
    return np.maximum(np.abs(K0), 1e-3 * np.abs(K0).max(axis=1, keepdims=True))


@dataclass(frozen=True)
class GainSolve:
    """The outcome of a gain solve."""

    K: NDArray[np.float64] | None
    """The best feasible gain found [N per state unit], or None if none beat the start."""
    start_value: float
    """Comfort of the start [-]."""
    value: float
    """Comfort of :attr:`K` (the start's if None) [-]."""
    evaluations: int
    """Design evaluations, counted as :func:`local_solve` counts them."""


def solve_gain(K0: NDArray[np.float64], R: NDArray[np.float64],
               measure_design: Callable[[D], TrialMeasures | None],
               sensitivity: Callable[[D, NDArray[np.float64]], MeasureSensitivity] | None,
               design_gain: Callable[[NDArray[np.float64], NDArray[np.float64]], D],
               *, stages: tuple[tuple[float, int], ...] = STAGES,
               rounds: int = 1) -> GainSolve:
    """Minimise comfort over the gain from ``K0`` (see the module docstring); with
    ``rounds`` > 1, the stages run again from the best gain found, its entries the new
    scales (a restart, while the round before improved the comfort by at least
    :data:`RESTART_GAIN`).

    Parameters
    ----------
    K0 : ndarray (2, n)
        Start gain [N per state unit] (its design feasible): a state feedback's (2, 12), or
        an LQG controller's regulator gain over the regulated state.
    R : ndarray (2, 2)
        Force weight of the matched weighting [1/N^2].
    measure_design : callable
        Design -> its measures, or None where there are none.
    sensitivity : callable, optional
        ``(design, directions)`` -> the Jacobians along ``directions`` (d, 2, n); None:
        forward differences (of :func:`local_solve`).
    design_gain : callable
        ``(K, R)`` -> the design of the gain (raising :class:`HalfcarError` where there is
        none, such as an unstable loop).
    stages : tuple
        ``(margin, iterations)`` per stage.
    rounds : int
        Rounds of the stages at most.
    """
    out = _solve_round(K0, R, measure_design, sensitivity, design_gain, stages)
    before = out.start_value
    for _ in range(rounds - 1):
        if out.K is None or not out.value < before * (1 - RESTART_GAIN):
            break
        before = out.value
        again = _solve_round(out.K, R, measure_design, sensitivity, design_gain, stages)
        better = again.K is not None and again.value < out.value
        out = GainSolve(again.K if better else out.K, out.start_value,
                        again.value if better else out.value,
                        out.evaluations + again.evaluations)
    return out


SCREEN_KEEP = 2
"""Starts of a screened gain solve (:func:`screen_gain`) that go on to the full solve."""


@dataclass(frozen=True)
class GainScreen:
    """The outcome of a screened gain solve."""

    start: int
    """Index of the start whose full solve is :attr:`solve` (-1 where no start's first stage
    found a feasible gain)."""
    solve: GainSolve
    """Its solve, :attr:`GainSolve.evaluations` counting every start's first stage too."""
    screened: tuple[float, ...]
    """Each start's comfort after the first stage [-] (NaN where it found no feasible
    gain)."""


def screen_gain(starts: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]],
                measure_design: Callable[[D], TrialMeasures | None],
                sensitivity: Callable[[D, NDArray[np.float64]], MeasureSensitivity] | None,
                design_gain: Callable[[NDArray[np.float64], NDArray[np.float64]], D],
                *, keep: int = SCREEN_KEEP, stages: tuple[tuple[float, int], ...] = STAGES,
                rounds: int = 1) -> GainScreen:
    """A multi-start of :func:`solve_gain`, screened: the first stage from each of ``starts``
    (``(K0, R)``, feasible or not), then the whole solve (``stages``, ``rounds``) from the
    ``keep`` starts whose first stage ended lowest; the best of those.

    The gain's landscape has many local optima, and which one a solve ends in is set early:
    measured on ``paper`` with every recommended ``[robustness]`` limit on (83 random weight
    sets of the central box, two rounds each), the starts whose first stage ended below
    0.215 all ended at 0.176-0.183, and the two lowest of each batch were the two best; a
    first stage costs some 2 s of CPU, a whole solve some 10 s.
    """
    first = [_solve_round(K0, R, measure_design, sensitivity, design_gain, stages[:1])
             for K0, R in starts]
    evaluations = sum(r.evaluations for r in first)
    screened = tuple(r.value if r.K is not None else math.nan for r in first)
    order = sorted((i for i, r in enumerate(first) if r.K is not None),
                   key=lambda i: (first[i].value, i))[:keep]
    best: tuple[int, GainSolve] | None = None
    for i in order:
        K0, R = starts[i]
        r = solve_gain(K0, R, measure_design, sensitivity, design_gain, stages=stages,
                       rounds=rounds)
        evaluations += r.evaluations
        if r.K is not None and (best is None or r.value < best[1].value):
            best = (i, r)
    if best is None:
        return GainScreen(-1, GainSolve(None, math.nan, math.nan, evaluations), screened)
    i, r = best
    return GainScreen(i, GainSolve(r.K, r.start_value, r.value, evaluations), screened)


def _solve_round(K0: NDArray[np.float64], R: NDArray[np.float64],
                 measure_design: Callable[[D], TrialMeasures | None],
                 sensitivity: Callable[[D, NDArray[np.float64]], MeasureSensitivity] | None,
                 design_gain: Callable[[NDArray[np.float64], NDArray[np.float64]], D],
                 stages: tuple[tuple[float, int], ...]) -> GainSolve:
    """One round of :func:`solve_gain`: the stages from ``K0``, scaled by its entries."""
    K0 = np.asarray(K0, dtype=float)
    scale = gain_scale(K0)
    directions = np.zeros((K0.size, *K0.shape))
    for j in range(K0.size):
        directions[j].flat[j] = scale.flat[j]
    designs: dict[bytes, D] = {}

    def gain(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return K0 + x.reshape(K0.shape) * scale

    def measure(x: NDArray[np.float64]) -> TrialMeasures | None:
        try:
            d = designs[x.tobytes()] = design_gain(gain(x), R)
        except HalfcarError:
            return None
        return measure_design(d)

    def jacobian(x: NDArray[np.float64]) -> MeasureSensitivity:
        assert sensitivity is not None
        d = designs.get(x.tobytes())
        return sensitivity(d if d is not None else design_gain(gain(x), R), directions)

    x = np.zeros(K0.size)
    evaluations = 0
    start = math.nan
    value = math.nan
    improved = False
    for margin, iterations in stages:
        r = local_solve(measure, x, [(-GAIN_BOX, GAIN_BOX)] * K0.size, "comfort", {},
                        max_iterations=iterations, margin=margin,
                        jacobian=jacobian if sensitivity is not None else None)
        evaluations += r.evaluations
        if math.isnan(start):
            start = value = r.start_value
        if r.x is not None and r.value < value:
            x, value, improved = r.x, r.value, True
        designs.clear()  # each stage measures anew from its start
    return GainSolve(gain(x) if improved else None, start, value, evaluations)


def plant_solver(plant: Plant, comfort: str
                 ) -> tuple[Callable[[Design], TrialMeasures | None],
                            Callable[[Design, NDArray[np.float64]], MeasureSensitivity],
                            Callable[[NDArray[np.float64], NDArray[np.float64]], Design]]:
    """The three callables of :func:`solve_gain` on ``plant``: the trial's measures, their
    exact Jacobians, the gain's design."""

    def measure_design(d: Design) -> TrialMeasures | None:
        try:
            return objectives.measure_design(plant, d, comfort=comfort)
        except HalfcarError:
            return None

    def sensitivity(d: Design, directions: NDArray[np.float64]) -> MeasureSensitivity:
        return objectives.measure_gain_sensitivity(plant, d, directions, comfort=comfort)

    def design_gain(K: NDArray[np.float64], R: NDArray[np.float64]) -> Design:
        return gain_design(plant.car, K, R)

    return measure_design, sensitivity, design_gain


LQG_STAGES: tuple[tuple[float, int], ...] = ((0.02, 100), (0.005, 40), (0.001, 25),
                                             (2e-4, 20))
"""``(margin, SLSQP iterations)`` of each stage of an LQG regulator's gain solve: fewer
iterations than :data:`STAGES` (a gradient costs 24 forward differences of the sampled loop,
some 0.25 s, where the state feedback's is exact)."""
LQG_FD_STEP = 5e-4
"""Forward-difference step of an LQG regulator's gain coordinates (a relative change of the
gain entry's scale). The sampled loop's covariance carries a relative rounding noise of some
1e-6 (its whole-loop Lyapunov equation spans metres to newtons): measured on ``paper-sensors``,
steps of 1e-5 and below give derivatives off by 50 % or of the wrong sign, 1e-4 off by 30 %
on the rear seat, 3e-4 to 1e-3 within 2-7 % of the central difference."""


def lqg_plant_solver(plant: Plant, comfort: str
                     ) -> tuple[Callable[[LqgController], TrialMeasures | None],
                                Callable[[LqgController, NDArray[np.float64]],
                                         MeasureSensitivity],
                                Callable[[NDArray[np.float64], NDArray[np.float64]],
                                         LqgController]]:
    """The three callables of :func:`solve_gain` for the regulator gain of ``plant``'s
    sampled LQG controller (its scenario's ``[lqg]`` structure and filter kept: the regulator
    alone is searched, :func:`~halfcar_tune.compute.robust_lqg.structured_lqg_of_gain`).

    The Jacobians are forward differences along the directions (step :data:`LQG_FD_STEP`),
    each perturbed loop measured with its disk margin at the frequencies of the start's dips
    alone and its slowest actuator-gain case alone (the least point of the margin's curve is
    stationary in frequency, and the gain stability is the slowest case's: both to first
    order, at a fraction of the cost: 7 ms a point instead of 27 ms on ``paper-sensors``).
    The values are the full measure's."""
    sp = objectives.sampled_plant(plant, comfort == "wk")
    last: list[tuple[LqgController, TrialMeasures]] = []
    """The last controller measured and its measures (its gradient follows)."""

    def measure_design(c: LqgController) -> TrialMeasures | None:
        try:
            m = objectives.measure_lqg_controller(plant, sp, c, comfort=comfort)
        except HalfcarError:
            return None
        last[:] = [(c, m)]
        return m

    def sensitivity(c: LqgController, directions: NDArray[np.float64]
                    ) -> MeasureSensitivity:
        m1 = (last[0][1] if last and last[0][0] is c
              else objectives.measure_lqg_controller(plant, sp, c, comfort=comfort))
        base = objectives.measure_lqg_controller(plant, sp, c, comfort=comfort, like=m1)
        names = list(base.constraints)
        c0 = np.array([base.constraints[n] for n in names])
        p0 = {k: np.array(v) for k, v in base.parts.items()}
        cols_p: dict[str, list[NDArray[np.float64]]] = {k: [] for k in p0}
        cols_c: list[NDArray[np.float64]] = []
        h = LQG_FD_STEP
        for d in directions:
            m = objectives.measure_lqg_controller(
                plant, sp, design_gain(c.K + h * d, np.eye(2)), comfort=comfort, like=m1)
            for k in p0:
                cols_p[k].append((np.array(m.parts[k]) - p0[k]) / h)
            cols_c.append((np.array([m.constraints[n] for n in names]) - c0) / h)
        return MeasureSensitivity(
            parts=m1.parts, parts_jacobian={k: np.array(v).T for k, v in cols_p.items()},
            constraints={n: m1.constraints[n] for n in names},
            constraints_jacobian=np.array(cols_c).T, evaluations=len(directions))

    names = objectives.design_state_names(sp)

    def design_gain(K: NDArray[np.float64], R: NDArray[np.float64]) -> LqgController:
        return objectives.lqg_controller(plant, "adm", GainSpec(K, R, "lqg", names), sp)

    return measure_design, sensitivity, design_gain

