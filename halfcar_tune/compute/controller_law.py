"""The law a sampled controller runs on the car: clip and anti-windup, in one place.

At every sample ``k`` the controller reads its sensors ``y[k]`` and computes

    u[k]  = C x[k] + D y[k]                       (the demand)
    ua[k] = clip(u[k], -max_force, +max_force)    (the command sent to the actuators)
    x[k+1] = A0 x[k] + B0 y[k] + G ua[k]

``ua[k]`` acts from the sample ``delay_samples`` after ``k``. ``G`` is where the controller's
own command enters its state (:attr:`~halfcar_tune.compute.lqg.LqgController.command_input`:
the command buffer its filter predicts from): the estimator is fed the force actually
applied, not the demand, which is the anti-windup (without a clip, ``A0 + G C`` and
``B0 + G D`` are the linear controller's ``A`` and ``B``).

This module is the Python implementation of the law (:func:`run_law`, float64 or float32);
the time-domain simulation (:mod:`halfcar_tune.compute.nonlinear`) and the exported C code
(:mod:`halfcar_tune.output.controller_c`) compute the same sums, and the tests replay each
against this one. :func:`balanced_law` gives the same law in a balanced realisation, the form
that is exported (fit for float32: the design coordinates span 1e9 in their entries).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from halfcar_tune.compute.lqg import LqgController
from halfcar_tune.errors import ParameterError

__all__ = ["BALANCED", "DESIGN", "STATIC", "ControllerLaw", "LawRun", "TypedLaw", "balanced_law",
           "law_of", "precision_error", "run_law", "step_law", "typed_law"]

Array = NDArray[np.float64]

DESIGN = "design"
"""The realisation the design computes: filter state (plant, road, Pade delay, actuator
forces), then the command buffer."""
BALANCED = "balanced"
"""The balanced realisation of the linear controller (equal, diagonal Gramians)."""
STATIC = "static"
"""A law without states (a state feedback: ``u = clip(D y)``)."""


@dataclass(frozen=True)
class ControllerLaw:
    """``u = C x + D y``, ``ua = clip(u)``, ``x+ = A0 x + B0 y + G ua`` (module docstring).

    Attributes
    ----------
    A0, B0, C, D, G : ndarray
        (nc, nc), (nc, ny), (2, nc), (2, ny), (nc, 2); SI units (y in the units of
        ``input_units``, ``u`` in N).
    max_force : ndarray
        (2,) clip of each command [N] (``inf``: no clip).
    sample_time : float
        [s].
    delay_samples : int
        Whole samples from reading ``y[k]`` to ``ua[k]`` acting.
    inputs, input_units, outputs, output_units : tuple of str
        Order and units of ``y`` and ``u``.
    realisation : str
        :data:`DESIGN` or :data:`BALANCED`.
    """

    A0: Array
    B0: Array
    C: Array
    D: Array
    G: Array
    max_force: Array
    sample_time: float
    delay_samples: int
    inputs: tuple[str, ...]
    input_units: tuple[str, ...]
    outputs: tuple[str, ...] = ("f1", "f2")
    output_units: tuple[str, ...] = ("N", "N")
    realisation: str = DESIGN

    @property
    def states(self) -> int:
        """Number of controller states ``nc``."""
        return int(self.A0.shape[0])

    def linear(self) -> tuple[Array, Array, Array, Array]:
        """``(A, B, C, D)`` of the law without the clip."""
        return self.A0 + self.G @ self.C, self.B0 + self.G @ self.D, self.C, self.D


def law_of(ctrl: LqgController, max_force: tuple[float, float] | Array) -> ControllerLaw:
    """The law of ``ctrl`` clipped at ``max_force`` [N] per actuator, in design coordinates.

    Raises
    ------
    ParameterError
        A ``max_force`` that is not two positive values, or a controller without its
        ``command_input``.
    """
    mf = np.asarray(max_force, dtype=float).reshape(-1)
    if mf.shape != (2,) or not np.all(mf > 0) or np.any(np.isnan(mf)):
        raise ParameterError(f"max_force must be two positive forces [N], got {max_force!r}")
    G = np.asarray(ctrl.command_input, dtype=float)
    nc = ctrl.A.shape[0]
    if G.shape != (nc, 2):  # without it the clip could not reach the estimator
        raise ParameterError(f"the controller's command_input is {G.shape}, not ({nc}, 2): "
                             "where its command enters its state is not known")
    return ControllerLaw(
        A0=ctrl.A - G @ ctrl.C, B0=ctrl.B - G @ ctrl.D, C=np.array(ctrl.C, dtype=float),
        D=np.array(ctrl.D, dtype=float), G=G, max_force=mf, sample_time=ctrl.sample_time,
        delay_samples=ctrl.delay_samples, inputs=ctrl.inputs, input_units=ctrl.input_units,
        outputs=ctrl.outputs, output_units=ctrl.output_units)


@dataclass(frozen=True)
class LawRun:
    """What :func:`run_law` computed.

    Attributes
    ----------
    demand : ndarray
        (N, 2) ``u[k]`` before the clip [N].
    command : ndarray
        (N, 2) ``ua[k]``, the clipped commands [N].
    state : ndarray
        (nc,) ``x[N]``, the state after the last sample.
    """

    demand: Array
    command: Array
    state: Array


@dataclass(frozen=True)
class TypedLaw:
    """A law's matrices in one floating type, ready to step (:func:`typed_law`)."""

    A0: NDArray[Any]
    B0: NDArray[Any]
    C: NDArray[Any]
    D: NDArray[Any]
    G: NDArray[Any]
    max_force: NDArray[Any]
    dtype: type[np.floating[Any]]


def typed_law(law: ControllerLaw, precision: str = "float64") -> TypedLaw:
    """``law``'s matrices in ``precision`` (``float64`` or ``float32``), C-contiguous.

    Raises
    ------
    ParameterError
        An unknown precision.
    """
    if precision not in ("float64", "float32"):
        raise ParameterError(f"unknown precision {precision!r} (known: float64, float32)")
    t: type[np.floating[Any]] = np.float32 if precision == "float32" else np.float64
    A0, B0, C, D, G, hi = (np.ascontiguousarray(M, dtype=t)
                           for M in (law.A0, law.B0, law.C, law.D, law.G, law.max_force))
    return TypedLaw(A0=A0, B0=B0, C=C, D=D, G=G, max_force=hi, dtype=t)


def _steps(A0, B0, C, D, G, hi, x, Y, demand, command):
    """The law over the rows of ``Y`` from ``x`` (updated in place), every sum in the type
    of the arrays and in the order of the exported C code: ``acc = 0``, then ``C x`` by
    column, then ``D y``, then (for the state) ``A0 x``, ``B0 y``, ``G u`` (plain Python;
    compiled by numba without fast-math, so that the order is kept)."""
    n = A0.shape[0]
    ny = D.shape[1]
    nu = C.shape[0]
    u = np.zeros(nu, dtype=x.dtype)
    nxt = np.zeros(n, dtype=x.dtype)
    zero = u[0]  # zero in the arrays' type
    for k in range(Y.shape[0]):
        for i in range(nu):
            acc = zero
            for j in range(n):
                acc += C[i, j] * x[j]
            for j in range(ny):
                acc += D[i, j] * Y[k, j]
            demand[k, i] = acc
            if acc > hi[i]:
                acc = hi[i]
            if acc < -hi[i]:
                acc = -hi[i]
            u[i] = acc
            command[k, i] = acc
        for i in range(n):
            acc = zero
            for j in range(n):
                acc += A0[i, j] * x[j]
            for j in range(ny):
                acc += B0[i, j] * Y[k, j]
            for j in range(nu):
                acc += G[i, j] * u[j]
            nxt[i] = acc
        for i in range(n):
            x[i] = nxt[i]


_KERNEL: Any = None


def _kernel() -> Any:
    """:func:`_steps` compiled (numba imported on first use, cached on disk)."""
    global _KERNEL
    if _KERNEL is None:
        import numba

        _KERNEL = numba.njit(cache=True, nogil=True)(_steps)
    return _KERNEL


def step_law(t: TypedLaw, x: NDArray[Any], Y: NDArray[Any]
             ) -> tuple[NDArray[Any], NDArray[Any], NDArray[Any]]:
    """The law in ``t``'s type over the sensor rows ``Y`` (N, ny) from the state ``x``:
    ``(demands (N, 2), commands (N, 2), state after)``, each sum in the order of the
    exported C code. The one Python implementation of the law: :func:`run_law` and
    :mod:`~halfcar_tune.compute.law_loop` step it."""
    xs = np.array(x, dtype=t.dtype)
    Yt = np.ascontiguousarray(Y, dtype=t.dtype).reshape(-1, t.D.shape[1])
    demand = np.empty((Yt.shape[0], t.C.shape[0]), dtype=t.dtype)
    command = np.empty_like(demand)
    _kernel()(t.A0, t.B0, t.C, t.D, t.G, t.max_force, xs, Yt, demand, command)
    return demand, command, xs


def run_law(law: ControllerLaw, y: Array, x0: Array | None = None, *,
            precision: str = "float64") -> LawRun:
    """Run ``law`` on the sensor samples ``y`` (N, ny) from ``x0`` (zero by default), in
    ``precision`` (``float64`` or ``float32``: every matrix, state and sum in that type, in
    the order the exported C code of that precision sums).

    Raises
    ------
    ParameterError
        ``y`` of the wrong width, or an unknown precision.
    """
    t = typed_law(law, precision)
    Y = np.asarray(y, dtype=float)
    if Y.ndim != 2 or Y.shape[1] != law.D.shape[1]:
        raise ParameterError(f"the sensor samples must be (N, {law.D.shape[1]}), got "
                             f"{Y.shape}")
    x0 = np.zeros(law.states) if x0 is None else np.asarray(x0, dtype=float)
    demand, command, x = step_law(t, x0, Y)
    return LawRun(demand=demand.astype(float), command=command.astype(float),
                  state=x.astype(float))


def _psd_factor(W: Array) -> Array:
    w, V = np.linalg.eigh(0.5 * (W + W.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


FLOOR = 1e-9
"""Hankel singular values below this fraction of the largest are floored there in the
balancing transform (a state that neither input reaches or the output does not see, to
working precision: its exact balancing would scale it without bound)."""


def balanced_law(law: ControllerLaw) -> tuple[ControllerLaw, Array]:
    """``law`` in the balanced realisation of its linear controller, and the Hankel
    singular values of its states.

    The transform ``x = T xb`` makes the controllability Gramian of ``(A, [B, G F])`` (``F``
    the clip: the anti-windup input reaches the state too) and the observability Gramian of
    ``(A, C)`` equal and diagonal (the square-root method, the Gramians solved after a
    diagonal prebalancing of ``A``, whose entries span 1e9). Every state is kept: ``T`` is a
    similarity (its inverse solved, values below :data:`FLOOR` floored), and every matrix of
    the law moves with it (``G`` too), so the law, the clip and the anti-windup are the
    same, to rounding. A law whose output does not depend on its state (a state feedback,
    whose state is only its commands in flight: the delay is the timing of the car, not of
    the law) has no state in the balanced form. A law whose controller is not stable (a
    balanced form needs finite Gramians) is returned as it is.
    """
    A, B, C, _ = law.linear()
    if law.states == 0 or not np.any(C):
        ny = law.D.shape[1]
        return replace(law, A0=np.zeros((0, 0)), B0=np.zeros((0, ny)), C=np.zeros((2, 0)),
                       G=np.zeros((0, 2)), realisation=STATIC), np.zeros(0)
    if not float(np.abs(np.linalg.eigvals(A)).max()) < 1.0:
        return law, np.zeros(0)
    _, (sc, _) = sla.matrix_balance(A, permute=False, separate=True)
    mf = np.where(np.isfinite(law.max_force), law.max_force, 1.0)
    A1 = (A * sc[None, :]) / sc[:, None]
    Bw = np.hstack([B, law.G * mf]) / sc[:, None]
    C1 = C * sc[None, :]
    Lc = _psd_factor(sla.solve_discrete_lyapunov(A1, Bw @ Bw.T))
    Lo = _psd_factor(sla.solve_discrete_lyapunov(A1.T, C1.T @ C1))
    _, hsv, Vt = np.linalg.svd(Lo.T @ Lc)
    T = sc[:, None] * ((Lc @ Vt.T) * np.maximum(hsv, FLOOR * hsv[0]) ** -0.5)
    Ti = np.linalg.inv(T)
    return replace(law, A0=Ti @ law.A0 @ T, B0=Ti @ law.B0, C=law.C @ T, G=Ti @ law.G,
                   realisation=BALANCED), hsv


def precision_error(law: ControllerLaw, y: Array, *, precision: str = "float32",
                    reference: ControllerLaw | None = None) -> Array:
    """The largest ``|ua_precision - ua_float64|`` [N] of each command when ``law`` runs in
    ``precision`` on the sensor samples ``y``, against ``reference`` (``law`` itself by
    default; the design's own realisation for an exported one) in float64.

    Raises
    ------
    ParameterError
        As :func:`run_law`.
    """
    ref = run_law(reference if reference is not None else law, y).command
    got = run_law(law, y, precision=precision).command
    return np.abs(got - ref).max(axis=0) if len(y) else np.zeros(2)
