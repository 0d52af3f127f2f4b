"""The gain's own measures of buildability: damping, steady step force, noise to force.

Each is a function of the gain ``K`` of ``u = -K x`` and the plant alone (no covariance),
with its exact derivative along a gain direction ``dK`` (for the refinement's gradients,
:func:`halfcar_tune.compute.sensitivity.x90_sensitivity` gives ``dK / d log10 w``):

* **damping ratios** ``zeta_k = -Re(lambda_k) / |lambda_k|`` of the eigenvalues of
  ``Acl = A - B K``; with right eigenvectors ``V`` and ``W = V^-1``,
  ``d lambda_k = (W (-B dK) V)_kk``, so
  ``d zeta = -d(Re lambda) / |lambda| + Re(lambda) (Re(lambda) d(Re lambda) + Im(lambda)
  d(Im lambda)) / |lambda|^3``;
* **steady force after a road step** ``h`` under both wheels: the equilibrium
  ``Acl x_s + G w = 0`` with ``w = [h, h, 0, 0]`` gives ``x_s = -Acl^-1 G w`` and the force
  ``f_s = -K x_s``; ``d x_s = Acl^-1 B dK x_s`` and ``d f_s = -dK x_s - K d x_s``;
* **force from sensor noise**: white noise of standard deviation ``s_j`` on each state gives
  each force the standard deviation ``n_i = sqrt(sum_j K_ij^2 s_j^2)``, and
  ``d n_i = sum_j K_ij s_j^2 dK_ij / n_i``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.model.vehicle import HalfCar

__all__ = ["GainMeasures", "gain_measures", "gain_measures_jacobian"]

CArray = NDArray[np.complex128]


@dataclass(frozen=True)
class GainMeasures:
    """A gain's damping, steady step force and noise force."""

    damping: NDArray[np.float64]
    """Damping ratio of each closed-loop eigenvalue [-] (1 for a real one)."""
    step_force: NDArray[np.float64]
    """(2,): steady commanded force of ``f1, f2`` after the road step [N] (0 without one)."""
    noise_force: NDArray[np.float64]
    """(2,): standard deviation of ``f1, f2`` from the sensor noise alone [N]."""

    @property
    def min_damping(self) -> float:
        """The least damping ratio [-]."""
        return float(self.damping.min())


def _noise_std(car: HalfCar, position_noise: float, rate_noise: float) -> NDArray[np.float64]:
    n = car.A.shape[0] // 2
    return np.r_[np.full(n, position_noise), np.full(n, rate_noise)]


def _step_input(car: HalfCar, height: float) -> NDArray[np.float64]:
    return car.G @ np.array([height, height, 0.0, 0.0])


def gain_measures(car: HalfCar, K: NDArray[np.float64], eigvals: CArray, *,
                  step_height: float = 0.0, position_noise: float = 1e-4,
                  rate_noise: float = 1e-3) -> GainMeasures:
    """The :class:`GainMeasures` of ``u = -K x`` on ``car``.

    Parameters
    ----------
    car : HalfCar
        The plant.
    K : ndarray, shape (2, 12)
        The gain [N per state unit].
    eigvals : ndarray, shape (12,)
        The eigenvalues of ``A - B K`` [1/s] (the design has them).
    step_height : float
        Height of the road step under both wheels [m]; 0: no step force.
    position_noise, rate_noise : float
        Noise standard deviation on each displacement [m, rad] and rate [m/s, rad/s] state.
    """
    r = np.abs(eigvals)
    damping = np.where(r > 0, -eigvals.real / np.where(r > 0, r, 1.0), 1.0)
    if step_height:
        xs = -np.linalg.solve(car.A - car.B @ K, _step_input(car, step_height))
        step = -K @ xs
    else:
        step = np.zeros(K.shape[0])
    s = _noise_std(car, position_noise, rate_noise)
    noise = np.sqrt(((K * s) ** 2).sum(axis=1))
    return GainMeasures(damping=damping, step_force=step, noise_force=noise)


@dataclass(frozen=True)
class GainJacobian:
    """Derivatives of :class:`GainMeasures` along gain directions ``dK`` (p directions)."""

    damping: NDArray[np.float64]
    """(12, p) [-]."""
    step_force: NDArray[np.float64]
    """(2, p) [N]."""
    noise_force: NDArray[np.float64]
    """(2, p) [N]."""


def gain_measures_jacobian(car: HalfCar, K: NDArray[np.float64], eigvals: CArray,
                           eigvecs: CArray, eigvecs_inv: CArray, dK: NDArray[np.float64], *,
                           step_height: float = 0.0, position_noise: float = 1e-4,
                           rate_noise: float = 1e-3) -> GainJacobian:
    """Exact derivatives of :func:`gain_measures` along ``dK`` (shape (p, 2, 12)), from the
    eigenvalue perturbation and the equilibrium equation (see the module docstring)."""
    B = car.B
    # d lambda_k per direction: diag(W (-B dK) V)
    left = eigvecs_inv @ B  # (12, 2)
    dlam = -np.einsum("ki,pij,jk->kp", left, dK, eigvecs)  # (12, p)
    a, b = eigvals.real[:, None], eigvals.imag[:, None]
    r = np.abs(eigvals)[:, None]
    da, db = dlam.real, dlam.imag
    safe = np.where(r > 0, r, 1.0)
    ddamp = np.where(r > 0, -da / safe + a * (a * da + b * db) / safe**3, 0.0)
    ddamp = np.where(np.abs(b) > 0, ddamp, 0.0)  # a real eigenvalue keeps zeta = 1
    p = dK.shape[0]
    if step_height:
        Acl = car.A - B @ K
        xs = -np.linalg.solve(Acl, _step_input(car, step_height))
        dKx = dK @ xs  # (p, 2)
        dxs = np.linalg.solve(Acl, B @ dKx.T)  # (12, p)
        dstep = -dKx.T - K @ dxs
    else:
        dstep = np.zeros((K.shape[0], p))
    s2 = _noise_std(car, position_noise, rate_noise) ** 2
    n = np.sqrt(((K**2) * s2).sum(axis=1))
    dnoise = np.einsum("ij,pij->ip", K * s2, dK) / np.where(n > 0, n, 1.0)[:, None]
    return GainJacobian(damping=ddamp, step_force=dstep, noise_force=dnoise)
