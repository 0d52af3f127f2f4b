"""Full weightings: the ``Q, R, N`` matrices of a design, and the weighting of any gain.

Bryson's rule (:func:`~halfcar_tune.compute.design.bryson`) gives the paper's designs ten
diagonal weights. Those cannot express the best buildable gains (docs/search.md): the search
therefore also moves the 2 x 12 gain ``K`` itself, and hands the result back as weights. Every
stabilising gain is the LQR gain of a weighting: with any ``R > 0``,

    ``Q = K' R K``,   ``N = K' R``   (the cost ``x'Qx + 2x'Nu + u'Ru = (u + K x)' R (u + K x)``),

the Riccati equation ``A'P + PA - (PB + N) R^-1 (B'P + N') + Q = 0`` has the solution ``P = 0``
(``Q - N R^-1 N' = 0``), which is stabilising exactly when ``A - B K`` is stable, and the
optimal gain ``R^-1 (B'P + N')`` is ``K`` again. :func:`matched_weights` builds it (with the
force weight ``R`` of the design the gain started from, so that the force scale stays the
user's); :func:`weights_design` designs any full weighting by the general Riccati solver, so
that a weights file (:mod:`halfcar_tune.output.weights_file`) gives back its gain.

These weights say no more than the gain (they are its LQR form, not a statement of what the
design trades), so the tables also give the gain's own figures (damping, static gains, the
robustness measures) beside them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.compute.design import Design
from halfcar_tune.compute.riccati import LqrProblem, lqr
from halfcar_tune.errors import DesignError
from halfcar_tune.model.vehicle import HalfCar

__all__ = ["GAIN_CONTROLLERS", "GAIN_METHOD", "GainSpec", "MatrixWeights", "gain_design",
           "matched_weights", "weights_design"]

GAIN_METHOD = "gain"
"""The :attr:`~halfcar_tune.compute.design.Design.method` of a design made from a gain."""

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class MatrixWeights:
    """A full LQR weighting on the plant state: ``min integral x'Qx + 2x'Nu + u'Ru dt``."""

    Q: Array
    """(12, 12) state weight [1 / (state unit)^2], symmetric positive semidefinite."""
    R: Array
    """(2, 2) force weight [1/N^2], symmetric positive definite."""
    N: Array
    """(12, 2) cross weight [1 / (state unit N)]."""

    def problem(self, car: HalfCar) -> LqrProblem:
        """The weighted problem on ``car``.

        Raises
        ------
        DesignError
            A matrix has the wrong shape or is not finite.
        """
        n, m = car.B.shape
        shapes = {"Q": (n, n), "R": (m, m), "N": (n, m)}
        for name, shape in shapes.items():
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape:
                raise DesignError(f"weighting {name} has shape {value.shape}, not {shape}")
            if not np.isfinite(value).all():
                raise DesignError(f"weighting {name} is not finite")
        Q = np.asarray(self.Q, dtype=float)
        R = np.asarray(self.R, dtype=float)
        return LqrProblem(car.A, car.B, 0.5 * (Q + Q.T), 0.5 * (R + R.T),
                          np.asarray(self.N, dtype=float))


GAIN_CONTROLLERS: tuple[str, ...] = ("state", "lqg")
"""What a :class:`GainSpec`'s gain is: ``state``, a continuous state feedback ``u = -K x``;
``lqg``, the regulator gain of a study's sampled LQG controller, ``u[k] = -K E[x[k+d] | y]``
over the regulated state (the scenario's filter and ``[lqg]`` structure around it)."""


MAX_LQG_STATES = 64
"""The most columns an ``lqg`` gain record may have (the design state: plant, road filter,
delay, actuator forces; 23 on ``paper-sensors``)."""


@dataclass(frozen=True, eq=False)
class GainSpec:
    """A design given by its gain: ``u = -K x``, weighted by :func:`matched_weights`."""

    K: Array
    """(2, 12) gain [N per state unit], rows f1, f2, columns the plant states (an ``lqg``
    gain: the sampled regulated state, with an actuator lag 2 x 14)."""
    R: Array
    """(2, 2) force weight of the matched weighting [1/N^2]."""
    controller: str = "state"
    """:data:`GAIN_CONTROLLERS`: ``state`` (continuous) or ``lqg`` (a sampled regulator)."""
    states: tuple[str, ...] = ()
    """An ``lqg`` gain's column names (the sampled plant's design state, checked where its
    controller is made); empty for a state feedback (the plant's 12 states)."""

    def weights(self) -> MatrixWeights:
        """The matched weighting (its LQR gain is :attr:`K`)."""
        return matched_weights(self.K, self.R)

    def to_record(self) -> dict[str, Any]:
        """Plain data (a trial's ``design_gain`` attribute): ``{"K": rows, "R": rows}``, and
        ``"controller": "lqg"`` for a sampled regulator."""
        out: dict[str, Any] = {"K": np.asarray(self.K, dtype=float).tolist(),
                               "R": np.asarray(self.R, dtype=float).tolist()}
        if self.controller != "state":
            out["controller"] = self.controller
        if self.states:
            out["states"] = list(self.states)
        return out

    @classmethod
    def from_record(cls, data: Any, shape: tuple[int, int] | None = None) -> GainSpec:
        """The spec of :meth:`to_record`'s data, checked: ``K`` of ``shape`` (default 2 x 12
        for a state feedback, 2 x n, 12 <= n <= :data:`MAX_LQG_STATES`, for an ``lqg``
        regulator, with as many ``states`` named if any) and ``R`` square of ``shape[0]``,
        finite, ``R`` symmetric positive definite.

        Raises
        ------
        ValueError
            The data is not such a record (the message says what is wrong).
        """
        if not isinstance(data, Mapping) or "K" not in data or "R" not in data:
            raise ValueError("a gain record needs K and R")
        controller = data.get("controller", "state")
        if controller not in GAIN_CONTROLLERS:
            raise ValueError(f"a gain record's controller must be one of "
                             f"{', '.join(GAIN_CONTROLLERS)}")
        try:
            K = np.array(data["K"], dtype=float)
            R = np.array(data["R"], dtype=float)
        except (TypeError, ValueError):
            raise ValueError("a gain record's K and R must be tables of numbers") from None
        states = data.get("states", [])
        if not (isinstance(states, list) and all(isinstance(v, str) for v in states)):
            raise ValueError("a gain record's states must be a list of names")
        if shape is None:
            n = K.shape[-1] if K.ndim == 2 else 12
            shape = (2, n if controller == "lqg" and 12 <= n <= MAX_LQG_STATES else 12)
        if states and len(states) != shape[1]:
            raise ValueError(f"a gain record names {len(states)} states for {shape[1]} "
                             "columns of K")
        if K.shape != shape or R.shape != (shape[0], shape[0]):
            raise ValueError(f"a gain record's K must be {shape[0]} x {shape[1]} and R "
                             f"{shape[0]} x {shape[0]} (got {K.shape} and {R.shape})")
        if not (np.isfinite(K).all() and np.isfinite(R).all()):
            raise ValueError("a gain record holds a value that is not finite")
        if not np.allclose(R, R.T, rtol=1e-9, atol=0.0) or not np.linalg.eigvalsh(
                0.5 * (R + R.T))[0] > 0:
            raise ValueError("a gain record's R must be symmetric positive definite")
        return cls(K, R, controller, tuple(states))


def matched_weights(K: Array, R: Array) -> MatrixWeights:
    """The weighting whose LQR gain is ``K`` (2, 12) [N per state unit], with force weight
    ``R`` (2, 2) [1/N^2]: ``Q = K'RK``, ``N = K'R`` (see the module docstring)."""
    K = np.asarray(K, dtype=float)
    R = 0.5 * (np.asarray(R, dtype=float) + np.asarray(R, dtype=float).T)
    Q = K.T @ R @ K
    return MatrixWeights(0.5 * (Q + Q.T), R, K.T @ R)


def gain_design(car: HalfCar, K: Array, R: Array) -> Design:
    """The design ``u = -K x`` of a gain searched directly, with its matched weighting
    (:func:`matched_weights`) as its problem and ``P = 0`` as its Riccati solution.

    Parameters
    ----------
    car : HalfCar
        The plant.
    K : ndarray (2, 12)
        Gain [N per state unit].
    R : ndarray (2, 2)
        Force weight of the weighting [1/N^2].

    Raises
    ------
    DesignError
        ``K`` is not finite, has the wrong shape, or does not stabilise the plant.
    """
    K = np.asarray(K, dtype=float)
    if K.shape != car.B.T.shape or not np.isfinite(K).all():
        raise DesignError(f"a gain of shape {car.B.T.shape} with finite entries is needed, "
                          f"not shape {K.shape}")
    lam, V = np.linalg.eig(car.A - car.B @ K)
    if not lam.real.max() < 0:
        raise DesignError(f"the gain does not stabilise the plant (spectral abscissa "
                          f"{lam.real.max():.3g})")
    prob = matched_weights(K, R).problem(car)
    return Design(GAIN_METHOD, K, np.zeros_like(car.A), prob, lam.astype(np.complex128),
                  V.astype(np.complex128))


def weights_design(car: HalfCar, weights: MatrixWeights) -> Design:
    """The LQR design of a full weighting (the general Riccati solver,
    :func:`~halfcar_tune.compute.riccati.lqr`).

    Raises
    ------
    DesignError
        As :func:`~halfcar_tune.compute.riccati.lqr` and :meth:`MatrixWeights.problem`.
    """
    prob = weights.problem(car)
    K, P, lam, V = lqr(prob)
    return Design(GAIN_METHOD, K, P, prob, lam, V)
