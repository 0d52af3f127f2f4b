"""Static behaviour of a closed loop: how it carries a weight and what a sensor offset costs.

At steady state every rate and acceleration is zero, so the loop reduces to its static gains.
The car's equilibrium under a constant generalised force ``F`` [N, N m] and actuator forces
``f`` is ``K q = Bq f + F`` (:class:`~halfcar_tune.model.vehicle.HalfCar`, Eq. 1). The
controller's static gain closes it:

- state feedback ``f = -K_q q`` (the gain's columns over the displacements):
  ``(K + Bq K_q) q = F``;
- a sampled controller of sensors ``y``: a displacement sensor reads ``c . q``, a rate sensor
  and an accelerometer read zero at rest, so ``y = C_q q + offset`` and ``f = K_0 y`` with
  ``K_0 = Cc (I - Ac)^-1 Bc + Dc`` the controller's DC gain (its command at rest equals the
  force applied, the delay and the actuator lag having unit static gain):
  ``(K - Bq K_0 C_q) q = F + Bq K_0 offset``.

The passive car's travel change under the same load is ``K^-1 F``'s; the ratio of the two at
each axle is what the robustness limits hold (1: as soft as the passive car; 0: levelled; a
negative ratio: the controller lifts the axle the weight pushes down, or sinks it).
The loop must be stable for any of this to mean anything; the caller checks that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from halfcar_tune.model.loads import LOAD_CASES, OFFSET_CASES, SensorOffset, StaticLoad
from halfcar_tune.model.sensors import SENSORS, sensor_coefficients
from halfcar_tune.model.vehicle import HalfCar

__all__ = [
    "LoadResponse",
    "OffsetResponse",
    "StaticBehaviour",
    "controller_dc_gain",
    "lqg_static",
    "lqg_step_force",
    "state_feedback_static",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LoadResponse:
    """The steady response to one static load."""

    load: StaticLoad
    travel: Array
    """(2,) change of the front and rear suspension travel [m] (negative: compressed)."""
    passive_travel: Array
    """(2,) the passive car's change under the same load [m]."""
    force: Array
    """(2,) the steady actuator forces ``f1, f2`` it asks [N]."""

    @property
    def ratio(self) -> Array:
        """(2,) travel change over the passive car's at each axle [-] (NaN where the passive
        car's does not move, below 1e-9 m)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(np.abs(self.passive_travel) > 1e-9,
                            self.travel / self.passive_travel, math.nan)


@dataclass(frozen=True)
class OffsetResponse:
    """The steady response to a constant offset on one sensor."""

    offset: SensorOffset
    sensor: str
    """The sensor whose reading is offset (a sensor of the set, or a state's name)."""
    force: Array
    """(2,) the steady actuator forces ``f1, f2`` [N]."""
    travel: Array
    """(2,) the steady travel change [m]."""


@dataclass(frozen=True)
class StaticBehaviour:
    """Every static load case and sensor offset of one loop."""

    loads: tuple[LoadResponse, ...]
    offsets: tuple[OffsetResponse, ...]

    def load(self, name: str) -> LoadResponse:
        """The response to the load case ``name``."""
        for r in self.loads:
            if r.load.name == name:
                return r
        raise KeyError(name)

    def worst_offset_force(self) -> float:
        """The largest steady force of any offset, either channel [N] (0 without offsets)."""
        return max((float(np.abs(r.force).max()) for r in self.offsets), default=0.0)


def _travel_rows(car: HalfCar) -> Array:
    p = car.params
    return np.array([[1.0, p.b1, 0, 0, -1.0, 0], [1.0, -p.b2, 0, 0, 0, -1.0]])


def _solve(car: HalfCar, stiffness: Array, load: Array, f_of_q: Array, f_free: Array
           ) -> tuple[Array, Array]:
    """``q`` of ``stiffness q = load`` and the forces ``f = f_of_q q + f_free``."""
    q = np.asarray(np.linalg.solve(stiffness, load), dtype=float)
    return q, f_of_q @ q + f_free


def state_feedback_static(car: HalfCar, K: Array, *,
                          loads: tuple[StaticLoad, ...] = LOAD_CASES) -> StaticBehaviour:
    """The static behaviour of ``u = -K x`` (``K`` (2, 12) [N per state unit]).

    Offsets: 1 mm on each absolute height the gain reads (``x, xp1, xp2, xt1, xt2``) and the
    ride-height offset's pitch equivalent (1 mm over the wheelbase) on ``theta``; the rate
    states are left out (a state-feedback design names no sensor for them).
    """
    Kq = K[:, :6]
    P = _travel_rows(car)
    Kst = car.K + car.Bq @ Kq
    out = []
    for case in loads:
        F = case.generalised_force(car.params)
        q, f = _solve(car, Kst, F, -Kq, np.zeros(2))
        out.append(LoadResponse(load=case, travel=P @ q, force=f,
                                passive_travel=P @ np.linalg.solve(car.K, F)))
    ride = next(o for o in OFFSET_CASES if o.quantity == "displacement")
    offsets = []
    wheelbase = car.params.b1 + car.params.b2
    for j, name in enumerate(car.states[:6]):
        e = np.zeros(6)
        e[j] = ride.value / wheelbase if name == "theta" else ride.value
        # f = -Kq (q + e): (K + Bq Kq) q = -Bq Kq e
        q, f = _solve(car, Kst, -car.Bq @ Kq @ e, -Kq, -Kq @ e)
        offsets.append(OffsetResponse(offset=ride, sensor=name, force=f, travel=P @ q))
    return StaticBehaviour(loads=tuple(out), offsets=tuple(offsets))


def controller_dc_gain(Ac: Array, Bc: Array, Cc: Array, Dc: Array) -> Array:
    """``Cc (I - Ac)^-1 Bc + Dc``: the static gain of a discrete controller (inf entries when
    ``Ac`` has an eigenvalue at 1, an integrator)."""
    n = Ac.shape[0]
    try:
        return np.asarray(Cc @ np.linalg.solve(np.eye(n) - Ac, Bc) + Dc, dtype=float)
    except np.linalg.LinAlgError:
        return np.full((Cc.shape[0], Bc.shape[1]), math.inf)


def lqg_static(car: HalfCar, sensors: tuple[str, ...], dc_gain: Array, *,
               loads: tuple[StaticLoad, ...] = LOAD_CASES,
               offsets: tuple[SensorOffset, ...] = OFFSET_CASES) -> StaticBehaviour:
    """The static behaviour of a sampled controller of ``sensors`` with DC gain ``dc_gain``
    (2, ny) [N per sensor unit] (:func:`controller_dc_gain`).

    Each offset of ``offsets`` is put on each sensor of its quantity in turn.
    """
    Cq = np.array([sensor_coefficients(s, car.params) if SENSORS[s].quantity == "displacement"
                   else (0.0,) * 6 for s in sensors])
    P = _travel_rows(car)
    Kst = car.K - car.Bq @ dc_gain @ Cq
    out = []
    for case in loads:
        F = case.generalised_force(car.params)
        q, f = _solve(car, Kst, F, dc_gain @ Cq, np.zeros(2))
        out.append(LoadResponse(load=case, travel=P @ q, force=f,
                                passive_travel=P @ np.linalg.solve(car.K, F)))
    resp = []
    for off in offsets:
        for i, s in enumerate(sensors):
            if SENSORS[s].quantity != off.quantity:
                continue
            e = np.zeros(len(sensors))
            e[i] = off.value
            q, f = _solve(car, Kst, car.Bq @ dc_gain @ e, dc_gain @ Cq, dc_gain @ e)
            resp.append(OffsetResponse(offset=off, sensor=s, force=f, travel=P @ q))
    return StaticBehaviour(loads=tuple(out), offsets=tuple(resp))


def lqg_step_force(car: HalfCar, sensors: tuple[str, ...], dc_gain: Array, height: float
                   ) -> Array:
    """(2,) the steady force [N] of a sampled controller (static gain ``dc_gain`` (2, ny)) after
    a road step of ``height`` [m] under both wheels: ``(K - Bq K_0 C_q) q = K_y [h, h]``.

    A uniform step lifts the whole car without deflecting anything, so a controller of
    relative and inertial-rate sensors asks nothing once the car has settled (the regulator's
    static gain on the state, which the plain LQG constraint used to hold, is not what acts).
    """
    Cq = np.array([sensor_coefficients(s, car.params) if SENSORS[s].quantity == "displacement"
                   else (0.0,) * 6 for s in sensors])
    q = np.linalg.solve(car.K - car.Bq @ dc_gain @ Cq, car.Ky @ np.array([height, height]))
    return np.asarray(dc_gain @ Cq @ q, dtype=float)
