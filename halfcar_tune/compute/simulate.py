"""Time-domain simulation of the closed loop on a generated road, discretised exactly.

The plant is driven by the road heights and their rates (Eq. 2). The rates enter only through
the tyre dampers, so with ``zeta = x - G1 y`` (``G1`` the columns of G on ``y'``) the state
equation needs the heights alone: ``zeta' = Acl zeta + (Acl G1 + G0) y``. That system, with
one ISO 2631-1 Wk filter per passenger acceleration, is discretised exactly for road heights
that vary linearly between samples (first-order hold, via the matrix exponential), and the
recursion runs mode by mode in C (:func:`scipy.signal.lfilter`), in chunks of bounded memory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import VARIABLES, plant_outputs
from halfcar_tune.compute.design import Design
from halfcar_tune.compute.evaluate import LAMBDA90, Plant
from halfcar_tune.errors import EvaluationError
from halfcar_tune.model.iso2631 import wk_filter
from halfcar_tune.model.road import RoadProfile, generate_profile

__all__ = ["SimulationResult", "simulate", "simulate_on_profile"]


@dataclass(frozen=True)
class SimulationResult:
    """Named time histories of one simulation."""

    t: NDArray[np.float64]
    """Time [s]."""
    outputs: dict[str, NDArray[np.float64]]
    """Every response of :data:`~halfcar_tune.compute.augmented.VARIABLES` [SI units]."""
    road: RoadProfile
    """The road driving it."""
    settle: float
    """Initial time [s] left out of the statistics (start-up transient)."""

    def _kept(self) -> slice:
        return slice(math.ceil(self.settle / self.road.dt), None)

    def x90(self) -> dict[str, float]:
        """Sample 90 % bound ``LAMBDA90 * std`` of each response after the transient."""
        k = self._kept()
        return {name: float(LAMBDA90 * np.std(v[k])) for name, v in self.outputs.items()}

    def x90_standard_error(self, batches: int = 20) -> dict[str, float]:
        """Relative standard error of each sample x90, from batch means of the variance.

        The record after the transient is cut into ``batches`` equal parts; the scatter of
        their variances estimates the error of the whole-record variance, and the relative
        error of x90 (a square root) is half the relative error of the variance.
        """
        k = self._kept()
        out = {}
        for name, v in self.outputs.items():
            parts = np.array_split(v[k], batches)
            var = np.array([np.mean(p**2) for p in parts])
            mean = var.mean()
            out[name] = float(0.5 * var.std(ddof=1) / math.sqrt(batches) / mean) if mean else 0.0
        return out

    def to_pandas(self):
        """The time histories as a :class:`pandas.DataFrame` indexed by time."""
        import pandas as pd

        data = {"y1": self.road.y1, "y2": self.road.y2, **self.outputs}
        return pd.DataFrame(data, index=pd.Index(self.t, name="t"))


def _foh(A: NDArray[np.float64], B: NDArray[np.float64], dt: float
         ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Exact first-order-hold discretisation: ``x[k+1] = Phi x[k] + G0 u[k] + G1 u[k+1]``."""
    n, m = B.shape
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * dt
    M[:n, n:n + m] = B * dt
    M[n:n + m, n + m:] = np.eye(m)
    E = sla.expm(M)
    Phi, Ga, Gb = E[:n, :n], E[:n, n:n + m], E[:n, n + m:]
    return Phi, Ga - Gb, Gb


def _simulation_system(plant: Plant, K: NDArray[np.float64]):
    """State, input and output matrices of ``[zeta, wk1, wk2]`` driven by ``y = [y1, y2]``."""
    car = plant.car
    G0, G1 = car.G[:, :2], car.G[:, 2:]
    Acl = car.A - car.B @ K
    V = car.passenger_acceleration_rows
    wk = wk_filter()
    n, nw = Acl.shape[0], wk.A.shape[0]
    N = n + 2 * nw
    A = np.zeros((N, N))
    B = np.zeros((N, 2))
    A[:n, :n] = Acl
    B[:n] = Acl @ G1 + G0
    for i, blk in enumerate((slice(n, n + nw), slice(n + nw, n + 2 * nw))):
        A[blk, blk] = wk.A
        A[blk, :n] = np.outer(wk.B, V[i])
        B[blk] = np.outer(wk.B, V[i] @ G1)
    # outputs: rows over the state x = zeta + G1 y, plus direct road terms
    Cx, Dy = plant_outputs(car)
    row = {name: i for i, name in enumerate(VARIABLES)}
    Cx[row["f1"]] = -K[0]
    Cx[row["f2"]] = -K[1]
    Cw = np.zeros((len(VARIABLES), N - n))
    Cw[row["xp1_acc_wk"], :nw] = wk.C
    Cw[row["xp2_acc_wk"], nw:] = wk.C
    C = np.hstack([Cx, Cw])
    D = Dy + Cx @ G1
    return A, B, C, D


def simulate_on_profile(
    plant: Plant, design: Design, road: RoadProfile, *, settle: float = 20.0,
    chunk: int = 100_000,
) -> SimulationResult:
    """Simulate a design on a given road profile (zero initial state).

    Parameters
    ----------
    plant : Plant
        Prepared scenario.
    design : Design
        The controller ``u = -K x``.
    road : RoadProfile
        Road heights at both wheels on a uniform grid.
    settle : float
        Start-up time [s] to leave out of the statistics.
    chunk : int
        Samples per block of the recursion (bounds memory).
    """
    A, B, C, D = _simulation_system(plant, design.K)
    if np.max(np.linalg.eigvals(A).real) >= 0:
        raise EvaluationError("the closed loop is unstable; it cannot be simulated")
    Phi, Ga, Gb = _foh(A, B, road.dt)
    lam, V = np.linalg.eig(Phi)
    Vinv = np.linalg.inv(V)
    from scipy.signal import lfilter

    u = np.vstack([road.y1, road.y2])  # (2, T)
    T = u.shape[1]
    Ba, Bb = Vinv @ Ga, Vinv @ Gb
    CV = C @ V
    out = np.empty((C.shape[0], T))
    q = np.zeros(lam.size, dtype=complex)  # modal state at the start of the chunk
    for start in range(0, T, chunk):
        stop = min(T, start + chunk)
        uk = u[:, start:stop]
        unext = u[:, start + 1:stop + 1]
        if unext.shape[1] < uk.shape[1]:  # the last sample has no successor: hold it
            unext = np.hstack([unext, uk[:, -1:]])
        drive = Ba @ uk + Bb @ unext  # input that takes q[k] to q[k+1]
        Q = np.empty((lam.size, stop - start), dtype=complex)
        for i, li in enumerate(lam):
            # q[k] for k in the chunk: q[start] = q, q[k+1] = li q[k] + drive[k]
            seq = np.concatenate([[q[i]], drive[i, :-1]])
            Q[i] = lfilter([1.0], [1.0, -li], seq)
        q = lam * Q[:, -1] + drive[:, -1]
        out[:, start:stop] = np.real(CV @ Q) + D @ uk
    outputs = {name: out[i] for i, name in enumerate(VARIABLES)}
    return SimulationResult(t=road.t, outputs=outputs, road=road, settle=settle)


def simulate(
    plant: Plant, design: Design, *, duration: float, rng: np.random.Generator,
    dt: float = 2e-3, settle: float = 20.0,
) -> SimulationResult:
    """Generate a road (:func:`~halfcar_tune.model.road.generate_profile`) and simulate on it.

    Parameters
    ----------
    plant : Plant
        Prepared scenario (its calibrated road is used).
    design : Design
        The controller.
    duration : float
        Length of the record after the transient [s].
    rng : numpy.random.Generator
        Source of randomness for the road.
    dt : float
        Largest time step [s]; adjusted so the wheelbase delay is a whole number of steps.
    settle : float
        Start-up time [s] simulated first and left out of the statistics.
    """
    road = generate_profile(
        plant.scenario.road, wheelbase=plant.car.params.wheelbase,
        duration=duration + settle, dt=dt, rng=rng,
    )
    return simulate_on_profile(plant, design, road, settle=settle)
