"""The search's gain task: from a Bryson trial's design, the gain solve
(:mod:`halfcar_tune.study.problem.gain_solve`, whose docstring gives the formulation and the
figures), handed back as a gain design: of a state feedback, its 2 x 12 gain; of an LQG
study, its controller's regulator gain (the scenario's filter and ``[lqg]`` structure
kept)."""

from __future__ import annotations

from collections.abc import Mapping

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
    solve_gain,
)

__all__ = ["STATE_ROUNDS", "lqg_start", "run_gain_task"]

STATE_ROUNDS = 2
"""Rounds of a state feedback's gain solve (:func:`solve_gain`: the second restarts from the
first's gain). Measured on ``paper`` (seed 0, the main job's two gain designs, with a disk
margin whose arithmetic differed by 3e-15 from today's, whose run ends at 0.16286): from
0.17538 to 0.17146 and from 0.16707 to 0.16255, about 20 s of CPU each; a third round gained 0.2 %
and 0.07 % (an LQG task keeps one round: its rounds cost minutes)."""


def run_gain_task(plant: Plant, method: str, comfort: str, params: Mapping[str, float],
                  controller: str = "state") -> tuple[GainSpec | None, int]:
    """Solve the gain task from the design of ``params`` (``w_<name>``, a Bryson trial's: a
    gain design is the start of no task): the improved gain and its weighting's ``R`` (None
    if none beat the start) and the evaluations spent. ``controller``: ``state`` (the
    continuous gain) or ``lqg`` (the sampled controller's regulator gain, in
    :data:`~halfcar_tune.study.problem.gain_solve.LQG_STAGES`)."""
    w = Weights(**{n: float(params[f"w_{n}"]) for n in TABLE3_VARIABLES})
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
    r = solve_gain(d0.K, R, *plant_solver(plant, comfort), rounds=STATE_ROUNDS)
    if r.K is None:
        return None, r.evaluations
    return GainSpec(r.K, R), r.evaluations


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
