"""The search's gain task: from a Bryson trial's design, the gain solve
(:mod:`halfcar_tune.study.problem.gain_solve`, whose docstring gives the formulation and the
figures), handed back as a gain design: of a state feedback, its 2 x 12 gain; of an LQG
study, its controller's regulator gain (the scenario's filter and ``[lqg]`` structure
kept)."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.compute.weighting import GainSpec
from halfcar_tune.errors import HalfcarError
from halfcar_tune.model.scenario import TABLE3_VARIABLES, Weights
from halfcar_tune.study.problem import objectives
from halfcar_tune.study.problem.gain_solve import (
    LQG_STAGES,
    lqg_plant_solver,
    plant_solver,
    screen_gain,
    solve_gain,
)

__all__ = ["QUICK_GAIN_ENV", "SCREEN_DECADES", "SCREEN_STARTS", "STATE_ROUNDS", "lqg_start",
           "quick_gain", "run_gain_task", "run_screened_gain_task", "screen_weights"]

QUICK_GAIN_ENV = "HALFCAR_QUICK_GAIN"
"""Environment variable: set (non-empty), a state feedback's study runs the quick gain
refinement, one gain task from the weights' comfort solve, one round and no screened task
(about 15 s of CPU instead of some 150 s on ``paper``), and the run says so. The test suite
sets it (``tests/conftest.py``) so that tests of a run's mechanics do not spend minutes in
gain solves; the tests of the gain refinement remove it (docs/search.md)."""


def quick_gain() -> bool:
    """Whether :data:`QUICK_GAIN_ENV` asks for the quick gain refinement."""
    return bool(os.environ.get(QUICK_GAIN_ENV))


SCREEN_STARTS = 32
"""Random weight sets a state feedback's screened gain task starts from
(:func:`run_screened_gain_task`). Measured on ``paper`` with every recommended
``[robustness]`` limit on: about one start in ten of the central box ends below 0.183 (8 of
83), and the screen keeps them; the task costs some 90 s of CPU."""
SCREEN_DECADES = 2.0
"""The random starts' weights are log-uniform within this many decades of 1 (Bryson's
normalisation: a weight 1 prices its response at its limit). The search box's outer decades
(down to 1e-3 and up to 1e3) give worse starts: from the first 32 sampled trials of a
200-trial study under the same limits, no first stage ended below 0.225."""

STATE_ROUNDS = 2
"""Rounds of a state feedback's gain solve (:func:`solve_gain`: the second restarts from the
first's gain). Measured on ``paper`` (seed 0, the main job's two gain designs, with a disk
margin whose arithmetic differed by 3e-15 from today's, whose run ends at 0.16286): from
0.17538 to 0.17146 and from 0.16707 to 0.16255, about 20 s of CPU each; a third round gained 0.2 %
and 0.07 % (an LQG task keeps one round: its rounds cost minutes)."""


def run_gain_task(plant: Plant, method: str, comfort: str, params: Mapping[str, float],
                  controller: str = "state", *, rounds: int = STATE_ROUNDS
                  ) -> tuple[GainSpec | None, int]:
    """Solve the gain task from the design of ``params`` (``w_<name>``, a Bryson trial's: a
    gain design is the start of no task): the improved gain and its weighting's ``R`` (None
    if none beat the start) and the evaluations spent. ``controller``: ``state`` (the
    continuous gain) or ``lqg`` (the sampled controller's regulator gain, in
    :data:`~halfcar_tune.study.problem.gain_solve.LQG_STAGES`, one round); ``rounds``: of a
    state feedback's solve."""
    w = _weights(params)
    try:
        d0 = objectives.design(plant, method, w)
        if controller == "lqg":
            sp = objectives.sampled_plant(plant, comfort == "wk")
            K0 = lqg_start(sp, objectives.lqg_controller(plant, method, w, sp).K)
    except HalfcarError:
        return None, 0
    assert d0.problem is not None
    R = np.asarray(d0.problem.R, dtype=float)
    if controller == "lqg":
        r = solve_gain(K0, R, *lqg_plant_solver(plant, comfort), stages=LQG_STAGES)
        if r.K is None:
            return None, r.evaluations
        return GainSpec(r.K, R, "lqg", objectives.design_state_names(sp)), r.evaluations
    r = solve_gain(d0.K, R, *plant_solver(plant, comfort), rounds=rounds)
    if r.K is None:
        return None, r.evaluations
    return GainSpec(r.K, R), r.evaluations


def screen_weights(rng: np.random.Generator, n: int = SCREEN_STARTS, *,
                   box: Mapping[str, tuple[float, float]] | None = None
                   ) -> tuple[dict[str, float], ...]:
    """``n`` random weight sets (``w_<name>``), the starts of a screened gain task: each
    weight log-uniform within :data:`SCREEN_DECADES` of 1, within ``box`` (``w_<name>`` ->
    the search box's ``(low, high)``) too where it is given (its whole range where the two
    do not overlap)."""
    lo = np.full(len(TABLE3_VARIABLES), -SCREEN_DECADES)
    hi = -lo
    for k, name in enumerate(TABLE3_VARIABLES):
        bounds = (box or {}).get(f"w_{name}")
        a, b = (-math.inf, math.inf) if bounds is None else (math.log10(v) for v in bounds)
        if max(a, lo[k]) < min(b, hi[k]):  # the central box within the search box
            lo[k], hi[k] = max(a, lo[k]), min(b, hi[k])
        else:  # no overlap: the search box's whole range
            lo[k], hi[k] = a, b
    logs = rng.uniform(lo, hi, size=(n, len(TABLE3_VARIABLES)))
    return tuple({f"w_{name}": float(10.0 ** v) for name, v in zip(TABLE3_VARIABLES, row,
                                                                   strict=True)}
                 for row in logs)


def run_screened_gain_task(plant: Plant, method: str, comfort: str,
                           starts: Sequence[Mapping[str, float]]
                           ) -> tuple[int, GainSpec | None, int]:
    """The screened gain solve of a state feedback (:func:`screen_gain`) from the designs of
    ``starts`` (weight sets, ``w_<name>``): the index of the start whose solve is kept, its
    gain and its weighting's ``R`` (-1 and None where no start found a feasible gain), and
    the evaluations spent. A start without a design is left out."""
    designs: list[tuple[int, NDArray[np.float64], NDArray[np.float64]]] = []
    for i, params in enumerate(starts):
        try:
            d = objectives.design(plant, method, _weights(params))
        except HalfcarError:
            continue
        assert d.problem is not None
        designs.append((i, d.K, np.asarray(d.problem.R, dtype=float)))
    r = screen_gain([(K, R) for _, K, R in designs], *plant_solver(plant, comfort),
                    rounds=STATE_ROUNDS)
    if r.solve.K is None:
        return -1, None, r.solve.evaluations
    i, _, R = designs[r.start]
    return i, GainSpec(r.solve.K, R), r.solve.evaluations


def _weights(params: Mapping[str, float]) -> Weights:
    """The ten weights of a trial's parameters (``w_<name>``)."""
    return Weights(**{n: float(params[f"w_{n}"]) for n in TABLE3_VARIABLES})


def lqg_start(sp: SampledPlant, K: NDArray[np.float64]) -> NDArray[np.float64]:
    """The start of an LQG regulator's gain solve: the weights' regulator gain ``K`` over
    the regulated state, as a gain over the whole design state (zero on the road-filter and
    delay states, which the solve may then use: their estimate carries the road the front
    wheel met to the rear wheel). Measured on ``paper-sensors`` from a 200-trial run's best
    design (0.6606): 0.4262 over the design state against 0.4428 over the regulated state,
    in the same stages and about the same time."""
    out = np.zeros((K.shape[0], sp.i_s.size))
    out[:, np.searchsorted(sp.i_s, sp.i_x)] = K
    return out
