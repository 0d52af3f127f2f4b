"""A controller's law in closed loop with the sampled linear car, in float64 or float32.

The word-length error that matters on the car is the closed loop's: a float32 controller
whose command differs from the float64 one drives the car a little differently, and its
sensors see that. :func:`closed_loop_precision_error` runs the sampled plant
(:class:`~halfcar_tune.compute.sampled.SampledPlant`: the exact discretisation, its road and
sensor noise drawn from ``rng``) twice on the same noise, once with the reference law in
float64 and once with the law under test in ``precision``
(:func:`~halfcar_tune.compute.controller_law.step_law`), the clip acting in both, and returns
the largest difference of the commands. The plant is linear (no end-stops, no lift-off): it
measures the controller's arithmetic, not the car's nonlinearities.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.controller_law import ControllerLaw, step_law, typed_law
from halfcar_tune.compute.sampled import SampledPlant
from halfcar_tune.errors import ParameterError

__all__ = ["closed_loop_commands", "closed_loop_precision_error", "loop_noise"]

Array = NDArray[np.float64]


def _run(sp: SampledPlant, law: ControllerLaw, precision: str, w: Array, v: Array) -> Array:
    """The commands sent (N, 2) of ``law`` on ``sp`` driven by the process noise ``w``
    (N, nz) and the sensor noise ``v`` (N, ny)."""
    nz = sp.Phi.shape[0]
    d = sp.delay_samples
    t = typed_law(law, precision)
    z = np.zeros(nz)
    x = np.zeros(law.states, dtype=t.dtype)
    sent = np.zeros((d + 1, 2))  # sent[j]: the command of j samples ago (j = 0 unused)
    held = np.zeros(2)  # the force acting over the last interval (what Dy sees)
    out = np.empty((w.shape[0], 2))
    for k in range(w.shape[0]):
        y = sp.Cy @ z + sp.Dy @ held + v[k]
        _, ua, x = step_law(t, x, y)
        u = ua[0].astype(float)
        out[k] = u
        if d == 0:
            a = u
        else:
            a = sent[d].copy()
            sent[2:] = sent[1:-1]
            sent[1] = u
        z = sp.Phi @ z + sp.Gam @ a + w[k]
        held = a
    return out


def loop_noise(sp: SampledPlant, seconds: float, rng: np.random.Generator
               ) -> tuple[Array, Array]:
    """``(w, v)``: ``seconds`` of the sampled process noise (N, nz) and sensor noise (N, ny)
    of ``sp``, drawn from ``rng``.

    Raises
    ------
    ParameterError
        ``seconds`` is not positive.
    """
    if not seconds > 0:
        raise ParameterError(f"seconds must be positive, got {seconds!r}")
    n = round(seconds / sp.sample_time)
    ev, V = np.linalg.eigh(0.5 * (sp.Qw + sp.Qw.T))
    Lw = V * np.sqrt(np.clip(ev, 0.0, None))
    w = rng.standard_normal((n, sp.Phi.shape[0])) @ Lw.T
    v = rng.standard_normal((n, sp.Rv.size)) * np.sqrt(sp.Rv)
    return w, v


def closed_loop_commands(sp: SampledPlant, law: ControllerLaw, noise: tuple[Array, Array],
                         *, precision: str = "float64") -> Array:
    """The commands sent (N, 2) [N] by ``law`` in ``precision`` in closed loop with ``sp``
    driven by ``noise`` (:func:`loop_noise`), from rest.

    Raises
    ------
    ParameterError
        ``law`` does not read ``sp``'s sensors or has another delay.
    """
    if law.inputs != sp.meas.names or law.delay_samples != sp.delay_samples:
        raise ParameterError("the law does not run on this sampled plant (sensors or delay)")
    return _run(sp, law, precision, *noise)


def closed_loop_precision_error(sp: SampledPlant, law: ControllerLaw, *,
                                reference: ControllerLaw | None = None,
                                precision: str = "float32", seconds: float = 20.0,
                                rng: np.random.Generator) -> Array:
    """The largest ``|u - u_ref|`` [N] of each command over ``seconds`` of the random road in
    closed loop (module docstring); ``reference`` (default ``law``) runs in float64.

    Raises
    ------
    ParameterError
        ``law`` does not read ``sp``'s sensors, or ``seconds`` is not positive.
    """
    noise = loop_noise(sp, seconds, rng)
    ref = closed_loop_commands(sp, reference if reference is not None else law, noise)
    got = closed_loop_commands(sp, law, noise, precision=precision)
    return np.abs(got - ref).max(axis=0)
