"""The sampled plant, an exported controller and their loop as python-control systems.

For a simulation team working in python-control: :func:`control_systems` returns
``control.StateSpace`` objects, discrete with ``dt`` the sample time, with named signals:

- ``plant``: inputs the commands ``f1_cmd, f2_cmd`` [N], then the unit-variance white noises
  that drive the road and the sensors (``w0, w1, ...`` over a factor of the sampled process
  noise, ``v_<sensor>`` scaled to each sensor's sample variance); outputs the sensors
  (``y_<sensor>``) and the responses of
  :data:`~halfcar_tune.compute.augmented.VARIABLES` (those the sampled plant computes). Its
  state is the sampled model's, then the commands sent and not yet acting (the delay), so a
  command of sample ``k`` acts from ``k + delay_samples``.
- ``controller``: the exported law without its clip (``A0 + G C, B0 + G D, C, D``: linear),
  inputs the sensors ``y_<sensor>`` in the law's order, outputs ``f1_cmd, f2_cmd``.
- ``closed_loop``: their interconnection (:func:`control.interconnect`), inputs the noises,
  outputs the responses then the commands.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.controller_law import ControllerLaw
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.errors import ParameterError

__all__ = ["COMMANDS", "ControlSystems", "control_systems"]

COMMANDS = ("f1_cmd", "f2_cmd")
"""Names of the command signals between controller and plant."""


@dataclass(frozen=True)
class ControlSystems:
    """``plant``, ``controller`` and ``closed_loop`` as ``control.StateSpace`` (module
    docstring); ``responses`` names the responses among the outputs."""

    plant: Any
    controller: Any
    closed_loop: Any
    responses: tuple[str, ...]


def _plant_matrices(sp: SampledPlant, responses: list[int]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    nz = sp.Phi.shape[0]
    ny = sp.Cy.shape[0]
    d = sp.delay_samples
    sees = bool(np.any(sp.Dy != 0))
    L = d + (1 if sees else 0)
    n = nz + 2 * L
    w, V = np.linalg.eigh(0.5 * (sp.Qw + sp.Qw.T))
    Lw = V * np.sqrt(np.clip(w, 0.0, None))
    nin = 2 + nz + ny
    A = np.zeros((n, n))
    B = np.zeros((n, nin))
    A[:nz, :nz] = sp.Phi
    B[:nz, 2:2 + nz] = Lw
    if d == 0:
        B[:nz, :2] = sp.Gam  # acts at once
    else:
        A[:nz, nz + 2 * (d - 1):nz + 2 * d] = sp.Gam  # the command of d samples ago
    if L:
        B[nz:nz + 2, :2] = np.eye(2)
        for j in range(1, L):
            A[nz + 2 * j:nz + 2 * j + 2, nz + 2 * (j - 1):nz + 2 * j] = np.eye(2)
    nr = len(responses)
    C = np.zeros((ny + nr, n))
    D = np.zeros((ny + nr, nin))
    C[:ny, :nz] = sp.Cy
    if sees:  # the force acting over the last interval: the command of d + 1 samples ago
        C[:ny, nz + 2 * (L - 1):nz + 2 * L] = sp.Dy
    D[:ny, 2 + nz:] = np.diag(np.sqrt(sp.Rv))
    force_rows = dict(zip(sp.plant.aug.force_rows, range(2), strict=True))
    for r, v in enumerate(responses):
        if sp.force_is_command and v in force_rows:
            j = force_rows[v]
            if d == 0:
                D[ny + r, j] = 1.0
            else:
                C[ny + r, nz + 2 * (d - 1) + j] = 1.0
        else:
            C[ny + r, :nz] = sp.out[v]
    return A, B, C, D


def control_systems(sp: SampledPlant, law: ControllerLaw) -> ControlSystems:
    """The plant ``sp``, the controller of ``law`` and their closed loop (module docstring).

    Raises
    ------
    ParameterError
        ``law`` does not read ``sp``'s sensors or has another sample time or delay.
    """
    import control

    if (law.inputs != sp.meas.names or abs(law.sample_time - sp.sample_time) > 1e-12
            or law.delay_samples != sp.delay_samples):
        raise ParameterError("the controller does not run on this sampled plant (its "
                             "sensors, sample time or delay differ)")
    responses = [i for i, row in enumerate(sp.out) if np.all(np.isfinite(row))]
    names = tuple(VARIABLES[i] for i in responses)
    A, B, C, D = _plant_matrices(sp, responses)
    nz = sp.Phi.shape[0]
    noise = [f"w{i}" for i in range(nz)] + [f"v_{s}" for s in sp.meas.names]
    measured = [f"y_{s}" for s in sp.meas.names]
    plant = control.ss(A, B, C, D, sp.sample_time, inputs=list(COMMANDS) + noise,
                       outputs=measured + list(names), name="plant")
    Ac, Bc, Cc, Dc = law.linear()
    controller = control.ss(Ac, Bc, Cc, Dc, law.sample_time, inputs=measured,
                            outputs=list(COMMANDS), name="controller")
    outs = [f"plant.{n}" for n in names] + [f"controller.{c}" for c in COMMANDS]
    closed = control.interconnect([plant, controller], inplist=[f"plant.{n}" for n in noise],
                                  outlist=outs, inputs=noise,
                                  outputs=list(names) + list(COMMANDS), name="closed_loop")
    return ControlSystems(plant=plant, controller=controller, closed_loop=closed,
                          responses=names)
