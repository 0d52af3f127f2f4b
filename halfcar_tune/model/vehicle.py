"""The 6-DOF half-car with two passenger seats (Esmailzadeh & Taghirad, Section 2.1).

Generalised coordinates, Eq. (3): ``q = [x, theta, xp1, xp2, xt1, xt2]`` (body bounce [m],
body pitch [rad], driver and rear-passenger vertical displacement [m], front and rear axle
vertical displacement [m]); all are absolute displacements from static equilibrium, positive
upwards, pitch positive nose-up. The front suspension and the driver's seat act on the body
at ``x + b1*theta`` and ``x + d1*theta``, the rear ones at ``x - b2*theta`` and ``x - d2*theta``.

M, C and K are assembled from the spring-damper elements (a Lagrange derivation,
docs/paper-notes.md §1) rather than retyped from Eq. (1): each element with stiffness ``k``,
damping ``c`` and deflection ``delta = a.q - r.y`` contributes ``k a a^T`` to K and
``k a r^T`` to the road stiffness matrix. K and C are therefore symmetric by construction;
the printed pitch row of Eq. (1) is not (it has the wrong sign on its ``xp1, xp2, xt1, xt2``
terms).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.errors import ParameterError
from halfcar_tune.model._params import param, validate

__all__ = [
    "COORDINATES",
    "INPUTS",
    "ROAD_INPUTS",
    "STATES",
    "HalfCar",
    "VehicleParams",
    "build_half_car",
    "natural_frequencies",
    "static_deflection",
]

GRAVITY = 9.80665
"""Standard gravity [m/s^2]."""

COORDINATES: tuple[str, ...] = ("x", "theta", "xp1", "xp2", "xt1", "xt2")
"""Generalised coordinates, Eq. (3)."""
STATES: tuple[str, ...] = COORDINATES + tuple(f"{c}_dot" for c in COORDINATES)
"""State names, Eq. (3): coordinates then their rates."""
INPUTS: tuple[str, ...] = ("f1", "f2")
"""Actuator forces [N], Eq. (4); positive pushes body and axle apart."""
ROAD_INPUTS: tuple[str, ...] = ("y1", "y2", "y1_dot", "y2_dot")
"""Road disturbance ``w`` of Eq. (4): front and rear road heights [m] and their rates [m/s]."""


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Physical parameters of the half-car, SI units; defaults are the paper's Nomenclature.

    Every field is validated on construction: masses, inertia, stiffnesses and lengths must be
    positive, dampings non-negative, all finite.
    """

    m: float = param(1794.4, unit="kg", doc="body mass")
    I_p: float = param(3443.05, unit="kg m^2", doc="body pitch inertia")
    m_p1: float = param(75.0, unit="kg", doc="driver mass")
    m_p2: float = param(75.0, unit="kg", doc="rear passenger mass")
    m_t1: float = param(87.15, unit="kg", doc="front axle mass")
    m_t2: float = param(140.04, unit="kg", doc="rear axle mass")
    k1: float = param(66824.2, unit="N/m", doc="front suspension stiffness")
    k2: float = param(18615.0, unit="N/m", doc="rear suspension stiffness")
    k_p1: float = param(14000.0, unit="N/m", doc="driver seat stiffness")
    k_p2: float = param(14000.0, unit="N/m", doc="rear seat stiffness")
    k_t1: float = param(101115.0, unit="N/m", doc="front tyre stiffness")
    k_t2: float = param(101115.0, unit="N/m", doc="rear tyre stiffness")
    c1: float = param(1190.0, unit="N s/m", kind="nonnegative", doc="front suspension damping")
    c2: float = param(1000.0, unit="N s/m", kind="nonnegative", doc="rear suspension damping")
    c_p1: float = param(50.2, unit="N s/m", kind="nonnegative", doc="driver seat damping")
    c_p2: float = param(62.1, unit="N s/m", kind="nonnegative", doc="rear seat damping")
    c_t1: float = param(14.6, unit="N s/m", kind="nonnegative", doc="front tyre damping")
    c_t2: float = param(14.6, unit="N s/m", kind="nonnegative", doc="rear tyre damping")
    b1: float = param(1.271, unit="m", doc="centre of mass to front axle")
    b2: float = param(1.713, unit="m", doc="centre of mass to rear axle")
    d1: float = param(0.481, unit="m", doc="centre of mass to driver seat (forward)")
    d2: float = param(1.313, unit="m", doc="centre of mass to rear seat (rearward)")

    def __post_init__(self) -> None:
        validate(self)

    @property
    def wheelbase(self) -> float:
        """Distance between the axles, ``b1 + b2`` [m]."""
        return self.b1 + self.b2

    @classmethod
    def field_docs(cls) -> dict[str, tuple[str, str]]:
        """Map each field to ``(unit, description)``."""
        return {f.name: (f.metadata["unit"], f.metadata["doc"]) for f in fields(cls)}


@dataclass(frozen=True)
class HalfCar:
    """Second-order and state-space matrices of the half-car, Eq. (1) and (2).

    ``M q'' + C q' + K q = Bq u + Ky y + Cy y'`` and ``x' = A x + B u + G w`` with
    ``x = [q, q']`` and ``w = [y1, y2, y1', y2']``.
    """

    params: VehicleParams
    M: NDArray[np.float64]
    """Mass matrix [kg, kg m^2], 6x6 diagonal."""
    C: NDArray[np.float64]
    """Damping matrix [N s/m, N s m/rad], 6x6 symmetric."""
    K: NDArray[np.float64]
    """Stiffness matrix [N/m, N m/rad], 6x6 symmetric."""
    Bq: NDArray[np.float64]
    """Actuator force distribution, 6x2 (generalised force per newton)."""
    Ky: NDArray[np.float64]
    """Road stiffness input [N/m], 6x2."""
    Cy: NDArray[np.float64]
    """Road damping input [N s/m], 6x2."""
    A: NDArray[np.float64]
    """State matrix, 12x12, Eq. (2)."""
    B: NDArray[np.float64]
    """Actuator input matrix, 12x2."""
    G: NDArray[np.float64]
    """Road input matrix, 12x4, for ``w = [y1, y2, y1', y2']``."""
    states: tuple[str, ...] = STATES
    inputs: tuple[str, ...] = INPUTS
    disturbances: tuple[str, ...] = ROAD_INPUTS

    def index(self, name: str) -> int:
        """Position of the state ``name`` in ``x``."""
        return self.states.index(name)

    @property
    def passenger_acceleration_rows(self) -> NDArray[np.float64]:
        """Rows ``v1, v2`` of Eq. (14): ``[xp1'', xp2''] = V x`` (no input or road term)."""
        return self.A[[self.index("xp1_dot"), self.index("xp2_dot")], :]


def _elements(p: VehicleParams) -> list[tuple[float, float, list[float], list[float]]]:
    """Spring-damper elements ``(k, c, a, r)`` with deflection ``a.q - r.y``."""
    return [
        (p.k1, p.c1, [1, p.b1, 0, 0, -1, 0], [0, 0]),  # front suspension
        (p.k2, p.c2, [1, -p.b2, 0, 0, 0, -1], [0, 0]),  # rear suspension
        (p.k_p1, p.c_p1, [1, p.d1, -1, 0, 0, 0], [0, 0]),  # driver seat
        (p.k_p2, p.c_p2, [1, -p.d2, 0, -1, 0, 0], [0, 0]),  # rear seat
        (p.k_t1, p.c_t1, [0, 0, 0, 0, 1, 0], [1, 0]),  # front tyre
        (p.k_t2, p.c_t2, [0, 0, 0, 0, 0, 1], [0, 1]),  # rear tyre
    ]


def build_half_car(params: VehicleParams | None = None) -> HalfCar:
    """Assemble M, C, K and the state-space model of Eq. (2) from the geometry.

    Parameters
    ----------
    params : VehicleParams, optional
        Vehicle parameters; the paper's Nomenclature if omitted.

    Returns
    -------
    HalfCar
        The matrices, with named states ``x, theta, xp1, xp2, xt1, xt2`` and their rates.
    """
    p = params if params is not None else VehicleParams()
    n = len(COORDINATES)
    K = np.zeros((n, n))
    C = np.zeros((n, n))
    Ky = np.zeros((n, 2))
    Cy = np.zeros((n, 2))
    for k, c, a_list, r_list in _elements(p):
        a = np.asarray(a_list, dtype=float)
        r = np.asarray(r_list, dtype=float)
        K += k * np.outer(a, a)
        C += c * np.outer(a, a)
        Ky += k * np.outer(a, r)
        Cy += c * np.outer(a, r)
    # The actuators act along the suspension elements: +f on the body, -f on the axle.
    Bq = np.array([[1, 1], [p.b1, -p.b2], [0, 0], [0, 0], [-1, 0], [0, -1]], dtype=float)
    M = np.diag([p.m, p.I_p, p.m_p1, p.m_p2, p.m_t1, p.m_t2])
    Z = np.zeros((n, n))
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        Minv = np.diag(1.0 / np.diag(M))
        A = np.block([[Z, np.eye(n)], [-Minv @ K, -Minv @ C]])
        B = np.vstack([np.zeros((n, 2)), Minv @ Bq])
        G = np.block([[np.zeros((n, 4))], [Minv @ Ky, Minv @ Cy]])
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(G))):
        raise ParameterError(
            "vehicle: the equations of motion overflow (stiffness or damping over mass is "
            "not a finite number); check the masses, inertias, stiffnesses and dampings")
    return HalfCar(params=p, M=M, C=C, K=K, Bq=Bq, Ky=Ky, Cy=Cy, A=A, B=B, G=G)


def natural_frequencies(car: HalfCar) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Undamped natural frequencies and mode shapes, from ``K phi = omega^2 M phi``.

    Returns
    -------
    freqs : ndarray, shape (6,)
        Natural frequencies [Hz], ascending.
    shapes : ndarray, shape (6, 6)
        Mass-normalised mode shapes, one per column, in the order of ``freqs``.
    """
    from scipy.linalg import eigh

    w2, phi = eigh(car.K, car.M)
    return np.sqrt(w2) / (2 * np.pi), phi


def static_deflection(car: HalfCar, *, g: float = GRAVITY) -> dict[str, float]:
    """Static equilibrium under gravity, relative to the unloaded springs.

    Solves ``K q_s = -g M 1_vertical`` (gravity acts on every coordinate but pitch).

    Returns
    -------
    dict
        ``q_<coordinate>`` for each coordinate [m or rad], ``tyre1``, ``tyre2``: the static
        tyre compressions [m] (positive), and ``load1``, ``load2``: the static wheel loads [N].
    """
    weight = -g * np.diag(car.M) * np.array([1, 0, 1, 1, 1, 1], dtype=float)
    qs = np.linalg.solve(car.K, weight)
    out = {f"q_{name}": float(v) for name, v in zip(COORDINATES, qs, strict=True)}
    p = car.params
    out["tyre1"] = float(-qs[4])
    out["tyre2"] = float(-qs[5])
    out["load1"] = p.k_t1 * out["tyre1"]
    out["load2"] = p.k_t2 * out["tyre2"]
    return out
