"""A state-feedback gain run as a sampled controller: ``u[k] = -K x[k]``, the state read at
the sample instants, the command acting ``d`` samples later and held.

The gain of a continuous design (or of a gain design of the search) is what a ``paper``
design is; a car runs it sampled. :func:`state_measurements` are the "sensors" of that
controller (the 12 states of the model, read exactly, without noise) and
:func:`state_feedback_controller` the controller, an
:class:`~halfcar_tune.compute.lqg.LqgController` without an estimator whose state is the
commands sent and not yet acting, so that the sampled loop's statistics
(:func:`~halfcar_tune.compute.lqg_statistics.evaluate_lqg`), its time-domain simulation and its
export are those of every sampled controller.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.compute.sampled import Measurements, SampledPlant
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.vehicle import COORDINATES, STATES

__all__ = ["STATE_UNITS", "state_feedback_controller", "state_measurements"]

Array = NDArray[np.float64]

STATE_UNITS: dict[str, str] = {
    **{c: ("rad" if c == "theta" else "m") for c in COORDINATES},
    **{f"{c}_dot": ("rad/s" if c == "theta" else "m/s") for c in COORDINATES},
}
"""SI unit of each state of :data:`~halfcar_tune.model.vehicle.STATES`."""


def state_measurements(plant: Plant) -> Measurements:
    """The 12 states of the model as measurements: exact (zero noise), in the order of
    :data:`~halfcar_tune.model.vehicle.STATES`."""
    ns = plant.aug.blocks["delay"].stop
    n = len(STATES)
    C = np.zeros((n, ns))
    C[:, :n] = np.eye(n)
    return Measurements(names=STATES, units=tuple(STATE_UNITS[s] for s in STATES), C=C,
                        D=np.zeros((n, 2)), e=np.zeros(n), densities=np.zeros(n))


def state_feedback_controller(sp: SampledPlant, K: Array) -> LqgController:
    """``u[k] = -K x[k]`` on ``sp`` (sampled on :func:`state_measurements`), its command
    acting ``sp.delay_samples`` later: the controller's state is that many commands, the
    newest first.

    Raises
    ------
    ParameterError
        ``K`` is not (2, 12), or ``sp`` does not measure the states.
    """
    K = np.asarray(K, dtype=float)
    n = len(STATES)
    if K.shape != (2, n):
        raise ParameterError(f"a state-feedback gain is (2, {n}), got {K.shape}")
    if sp.meas.names != STATES:
        raise ParameterError("the sampled plant does not measure the states "
                             "(sample it on state_measurements)")
    d = sp.delay_samples
    nc = 2 * d
    A = np.zeros((nc, nc))
    B = np.zeros((nc, n))
    C = np.zeros((2, nc))
    G = np.zeros((nc, 2))
    apply_row = np.zeros((2, 0))
    if d:
        B[:2] = -K
        G[:2] = np.eye(2)
        for j in range(1, d):
            A[2 * j:2 * j + 2, 2 * (j - 1):2 * j] = np.eye(2)
        apply_row = np.zeros((2, nc))
        apply_row[:, nc - 2:] = np.eye(2)
    return LqgController(A=A, B=B, C=C, D=-K, sample_time=sp.sample_time, delay_samples=d,
                         inputs=STATES, input_units=sp.meas.units, K=K, buffer=d,
                         apply_row=apply_row, held_row=np.zeros((2, nc)), command_input=G,
                         plain=False)
