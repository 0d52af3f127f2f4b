"""The robust sampled LQG controller: loop-transfer recovery, a washout and a travel stiffness.

:mod:`halfcar_tune.model.lqg_structure` says why; here is how. From a scenario's
:class:`~halfcar_tune.model.lqg_structure.LqgStructure`:

1. the filter is the Kalman filter of a model whose process noise has ``recovery_force^2``
   more variance per sample on each actuator input, ``Qw + q Gam Gam'`` (the true plant and
   its noise are unchanged: the loop is evaluated on them);
2. the controller of :func:`~halfcar_tune.compute.lqg.lqg_design` on that model computes the
   command ``u[k] = C xc[k] + D y[k]``; with a washout at ``f_w`` the force commanded is
   ``u[k] - w[k] - K_t y[k]``, ``w[k+1] = b w[k] + (1 - b) u[k]`` with
   ``b = exp(-2 pi f_w T)`` (a first-order low-pass: ``u - w`` has zero static gain) and
   ``K_t`` the travel stiffness on each axle's travel sensor;
3. the controller's command buffer, from which its filter predicts the force acting, holds
   the force commanded after 2., so the filter is fed what the actuators are asked.

The result is an :class:`~halfcar_tune.compute.lqg.LqgController` like any other (two more
states with a washout), marked ``plain=False``: its filter is not the optimal one of the true
noise, so :func:`~halfcar_tune.compute.lqg_statistics.evaluate_lqg` solves its covariance from
the whole loop's Lyapunov equation and its stability from the whole loop's eigenvalues.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.lqg import LqgController, controller_of_gain, lqg_design
from halfcar_tune.compute.riccati import LqrProblem
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.lqg_structure import LqgStructure

__all__ = ["recovered_plant", "structured_lqg_design", "structured_lqg_of_gain",
           "washed_controller"]

Array = NDArray[np.float64]

_RECOVERED: dict[tuple[int, float], tuple[SampledPlant, SampledPlant]] = {}


def recovered_plant(sp: SampledPlant, recovery_force: float) -> SampledPlant:
    """``sp`` with ``recovery_force^2 Gam Gam'`` [N^2 per sample] added to its process noise,
    the model the recovered filter is designed on (cached per plant and force)."""
    key = (id(sp), float(recovery_force))
    hit = _RECOVERED.get(key)
    if hit is not None and hit[0] is sp:
        return hit[1]
    q = float(recovery_force) ** 2
    out = replace(sp, Qw=sp.Qw + q * (sp.Gam @ sp.Gam.T))
    if len(_RECOVERED) > 32:
        _RECOVERED.clear()
    _RECOVERED[key] = (sp, out)
    return out


def washed_controller(sp: SampledPlant, ctrl: LqgController, *, washout: float | None,
                      travel_stiffness: float | None) -> LqgController:
    """``ctrl`` with its command washed out at ``washout`` [Hz] and ``travel_stiffness``
    [N/m] on each axle's travel sensor (module docstring, step 2); ``ctrl`` unchanged when
    both are off."""
    if not washout and not travel_stiffness:
        return ctrl
    nc, ny = ctrl.B.shape
    L = ctrl.buffer
    ns = nc - 2 * L
    Dk = np.zeros((2, ny))
    if travel_stiffness:
        for axle, name in enumerate(("travel1", "travel2")):
            if name not in ctrl.inputs:
                raise ParameterError(f"lqg.travel_stiffness needs the sensor {name} in "
                                     "[sensors.noise]")
            Dk[axle, ctrl.inputs.index(name)] = -float(travel_stiffness)
    nw = 2 if washout else 0
    A = np.zeros((nc + nw, nc + nw))
    B = np.zeros((nc + nw, ny))
    A[:nc, :nc] = ctrl.A
    B[:nc] = ctrl.B
    C = np.zeros((2, nc + nw))
    C[:, :nc] = ctrl.C
    D = ctrl.D + Dk
    if washout:
        b = math.exp(-2 * math.pi * washout * ctrl.sample_time)
        C[:, nc:] = -np.eye(2)
        A[nc:, :nc] = (1 - b) * ctrl.C
        A[nc:, nc:] = b * np.eye(2)
        B[nc:] = (1 - b) * ctrl.D
    # the force commanded, C xc + D y, replaces the command wherever the controller uses it:
    # its buffer (L > 0), or its one-step prediction (no delay)
    if L:
        A[ns:ns + 2] = C
        B[ns:ns + 2] = D
    if ctrl.delay_samples == 0:
        Gam = sp.Gam[sp.i_s]
        A[:ns] += Gam @ (C - np.hstack([ctrl.C, np.zeros((2, nw))]))
        B[:ns] += Gam @ Dk
    pad = np.zeros((2, nw))
    G = np.vstack([ctrl.command_input, np.zeros((nw, 2))])
    return replace(ctrl, A=A, B=B, C=C, D=D, plain=False, command_input=G,
                   apply_row=(np.hstack([ctrl.apply_row, pad]) if ctrl.apply_row.size
                              else ctrl.apply_row),
                   held_row=np.hstack([ctrl.held_row, pad]))


def structured_lqg_design(sp: SampledPlant, problem: LqrProblem, structure: LqgStructure
                          ) -> LqgController:
    """The sampled LQG controller of ``problem`` on ``sp`` with ``structure``'s recovery,
    washout and travel stiffness (the plain :func:`~halfcar_tune.compute.lqg.lqg_design`
    when ``structure`` sets none).

    Raises
    ------
    DesignError, EvaluationError
        As :func:`~halfcar_tune.compute.lqg.lqg_design`.
    ParameterError
        A travel stiffness without the travel sensors.
    """
    if not structure.any:
        return lqg_design(sp, problem)
    model = recovered_plant(sp, structure.recovery_force) if structure.recovery_force else sp
    return _structured(sp, lqg_design(model, problem), structure)


def structured_lqg_of_gain(sp: SampledPlant, K: Array, structure: LqgStructure
                           ) -> LqgController:
    """The controller of ``structure`` (its recovered filter, washout and travel stiffness)
    that applies the regulator gain ``K`` [N per state unit] to the prediction of the
    filtered state, ``u = -K E[s[k+d] | y]`` (:func:`~halfcar_tune.compute.lqg.
    controller_of_gain`), ``K`` (2, ns) over the whole design state (the plant, the road
    filter and the rear wheel's delay states, the actuator forces with a lag: the
    estimate's road states carry the front wheel's road to the rear's) or (2, nx) over the
    regulated state: a regulator searched directly instead of solved from weights (the LQG
    gain task, :mod:`halfcar_tune.study.problem.gain_solve`).

    Raises
    ------
    ParameterError
        ``K`` fits neither state, or a travel stiffness without the travel sensors.
    EvaluationError
        The Kalman filter cannot be computed.
    """
    K = np.asarray(K, dtype=float)
    if K.shape not in ((2, sp.i_s.size), (2, sp.i_x.size)):
        raise ParameterError(f"an LQG regulator gain must be 2 x {sp.i_s.size} (the design "
                             f"state) or 2 x {sp.i_x.size} (the regulated state), not "
                             f"{K.shape[0]} x {K.shape[1]}")
    model = recovered_plant(sp, structure.recovery_force) if structure.recovery_force else sp
    return _structured(sp, controller_of_gain(model, K), structure)


def _structured(sp: SampledPlant, ctrl: LqgController, structure: LqgStructure
                ) -> LqgController:
    """``ctrl``, designed on ``structure``'s model of ``sp``, with its washout and travel
    stiffness (marked not plain where its filter is the recovered one)."""
    if structure.recovery_force:
        ctrl = replace(ctrl, plain=False)
    return washed_controller(sp, ctrl, washout=structure.washout,
                             travel_stiffness=structure.travel_stiffness)
