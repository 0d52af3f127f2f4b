"""Time-domain simulation of a design with the nonlinearities of the real car.

The linear part is the plant of Eq. (2), ``x' = A x + B f + G w`` with ``w = [y1, y2, y1',
y2']``, closed by the state feedback ``u = -K x``; with a declared actuator bandwidth the force
is a state too, ``f' = 2 pi bw (u - f)``. Every nonlinearity is piecewise affine in the state,
so the loop is discretised exactly (matrix exponential, road linear between its samples) once
for each pattern of active pieces, and the pattern is chosen from the state at the start of
each step (a switch is therefore late by at most one step, 0.5 ms by default):

* **actuator saturation**: the command is ``clip(-K x, +-max_force)``; a saturated actuator's
  command is a constant over the step instead of ``-K x``;
* **tyre lift-off**: the tyre pushes only, its total force is ``max(0, N + F)`` with ``N`` the
  static wheel load (:func:`~halfcar_tune.model.vehicle.static_deflection`) and ``F =
  -k_t (xt - y) - c_t (xt' - y')`` the linear tyre force; an airborne wheel's dynamics have no
  tyre and carry the constant ``-N`` (the linear model's coordinates are from the loaded
  equilibrium);
* **end-stops**: beyond the travel limit ``+-L`` a bump-stop of stiffness ``k_s`` pushes along
  the suspension, ``-k_s (travel - clip(travel, -L, L))``: in contact, a stiffness ``k_s`` in
  parallel with the spring and a constant ``+-k_s L``.

That is 2 x 2 x 2 pieces per axle, 64 discretisations (only those the switches allow are
computed, some 20 ms).
Each is switchable (:class:`Nonlinearities`). With all off the recursion is the exact
discretisation of the linear closed loop, the same as
:func:`~halfcar_tune.compute.simulate.simulate_on_profile` to rounding. The step loop
(:mod:`halfcar_tune.compute.nonlinear_kernel`) is compiled with numba (imported on first use,
compiled once and cached on disk); the ISO 2631-1 Wk filters of the seat accelerations run
inside it, discretised exactly for an acceleration linear between samples. The same loop
runs a sampled controller (:mod:`halfcar_tune.compute.nonlinear_sampled`). This module builds
the model's matrices and collects the results.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import UNITS, VARIABLES
from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.compute.nonlinear_kernel import step_loop
from halfcar_tune.errors import EvaluationError, ParameterError
from halfcar_tune.model.iso2631 import wk_filter
from halfcar_tune.model.road import RoadProfile
from halfcar_tune.model.vehicle import static_deflection

__all__ = [
    "DEFAULT_DT",
    "NONLINEAR_OUTPUTS",
    "NONLINEAR_UNITS",
    "Hardware",
    "NonlinearResult",
    "Nonlinearities",
    "check_run_options",
    "hardware_of",
    "run_loop",
    "simulate_nonlinear",
]

DEFAULT_DT = 5e-4
"""Default largest time step [s] (adjusted down so the wheelbase delay is whole steps)."""

NONLINEAR_OUTPUTS: tuple[str, ...] = (
    *VARIABLES, "f1_cmd", "f2_cmd", "tyre_force1", "tyre_force2", "stop_force1", "stop_force2",
)
"""Recorded responses: every one of :data:`~halfcar_tune.compute.augmented.VARIABLES`
(``f1, f2`` the forces the actuators exert), the commands ``-K x`` before the clip, the
total tyre forces (static load included, positive pushing the axle up) and the bump-stop
forces (positive pushing body and axle apart)."""

NONLINEAR_UNITS: dict[str, str] = {
    **UNITS, "f1_cmd": "N", "f2_cmd": "N", "tyre_force1": "N", "tyre_force2": "N",
    "stop_force1": "N", "stop_force2": "N",
}
"""SI unit of each of :data:`NONLINEAR_OUTPUTS`."""

@dataclass(frozen=True)
class Nonlinearities:
    """Which nonlinearities are on (each only where the scenario declares it)."""

    saturation: bool = True
    """Clip the actuator command at ``+-max_force``."""
    lag: bool = True
    """The first-order actuator lag, if ``[actuator] bandwidth`` is declared."""
    lift_off: bool = True
    """The tyre pushes only."""
    stops: bool = True
    """The end-stops, if ``[stops]`` is declared."""

    @classmethod
    def none(cls) -> Nonlinearities:
        """Everything off: the linear closed loop."""
        return cls(saturation=False, lag=False, lift_off=False, stops=False)


@dataclass(frozen=True)
class Hardware:
    """The resolved numbers of the nonlinearities of one scenario, SI units."""

    max_force: tuple[float, float]
    """Force limit of each actuator [N]."""
    bandwidth: float | None
    """Actuator lag corner frequency [Hz], None: no lag."""
    travel: tuple[float, float] | None
    """Travel limits front and rear [m], None: no end-stops."""
    stop_stiffness: tuple[float, float]
    """Bump-stop stiffness front and rear [N/m]."""
    static_load: tuple[float, float]
    """Static wheel loads front and rear [N]."""


def hardware_of(plant: Plant) -> Hardware:
    """The :class:`Hardware` of a prepared scenario (its ``[actuator]``, ``[stops]``,
    ``[limits]`` force limits and vehicle)."""
    s = plant.scenario
    p = plant.car.params
    st = static_deflection(plant.car)
    stops = s.stops
    return Hardware(
        max_force=s.actuator.force_limits(s.limits.f1, s.limits.f2),
        bandwidth=s.actuator.bandwidth,
        travel=None if stops is None else (stops.travel1, stops.travel2),
        stop_stiffness=(0.0, 0.0) if stops is None else stops.stiffnesses(p.k1, p.k2),
        static_load=(st["load1"], st["load2"]),
    )


@dataclass(frozen=True)
class NonlinearResult:
    """Named time histories of one nonlinear simulation, and how often each nonlinearity
    acted."""

    t: NDArray[np.float64]
    """Recorded times [s] (every ``record_every``-th step)."""
    outputs: dict[str, NDArray[np.float64]]
    """Each of :data:`NONLINEAR_OUTPUTS` at the times ``t`` [SI units]."""
    dt: float
    """Time step of the recursion [s]."""
    record_every: int
    """Steps between recorded samples."""
    settle: float
    """Initial time [s] left out of the fractions and of :meth:`kept`."""
    hardware: Hardware
    switches: Nonlinearities
    saturated_fraction: tuple[float, float]
    """Fraction of the steps after ``settle`` in which each actuator's command exceeds its
    limit (zero when saturation is off)."""
    lift_off_fraction: tuple[float, float]
    """Fraction of the steps after ``settle`` in which each tyre carries no load (zero when
    lift-off is off)."""
    stop_fraction: tuple[float, float]
    """Fraction of the steps after ``settle`` in which each end-stop is engaged."""
    stop_hits: tuple[int, int]
    """Number of times each end-stop engages after ``settle``."""
    diverged: bool
    """The state left ``+-1e3`` (SI units) and the simulation stopped; the outputs after
    that are NaN."""
    units: dict[str, str] = field(default_factory=lambda: dict(NONLINEAR_UNITS))
    sensor_samples: NDArray[np.float64] | None = None
    """A sampled controller's sensor samples ``y[k]`` (samples, ny) as it read them (noise
    included), in the order of its inputs, when they were asked for
    (``simulate_sampled(keep_sensors=True)``); None otherwise."""

    def kept(self) -> slice:
        """The recorded samples after ``settle``."""
        return slice(math.ceil(self.settle / (self.dt * self.record_every) - 1e-9), None)

    def x90(self) -> dict[str, float]:
        """90 % bound of ``|y|`` of each response after ``settle`` (the sample quantile)."""
        k = self.kept()
        return {n: float(np.quantile(np.abs(v[k]), 0.9)) for n, v in self.outputs.items()}

    def to_pandas(self) -> Any:
        """The time histories as a :class:`pandas.DataFrame` indexed by time."""
        import pandas as pd

        return pd.DataFrame(self.outputs, index=pd.Index(self.t, name="t"))


def _discretise(A: NDArray[np.float64], Bin: NDArray[np.float64], dt: float
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``Phi = e^{A dt}``, ``Gamma0 Bin`` and ``Gamma1 Bin`` with ``Gamma0 = int_0^dt
    e^{A (dt - t)} dt`` and ``Gamma1 = int_0^dt e^{A (dt - t)} t dt``: the input
    ``u(t) = u0 + v t`` over a step takes ``x`` to ``Phi x + Gamma0 Bin u0 + Gamma1 Bin v``."""
    n, m = Bin.shape
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A
    M[:n, n:n + m] = Bin
    M[n:n + m, n + m:] = np.eye(m)
    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:n + m], E[:n, n + m:]


@dataclass(frozen=True)
class _System:
    """Matrices of the recursion for one design, scenario, switch set and time step."""

    Phi: NDArray[np.float64]  # (64, ns, ns): one per pattern sat + 4 lift + 16 stop
    Hu: NDArray[np.float64]  # (64, ns, 2): saturated commands, constant over the step
    Hc: NDArray[np.float64]  # (64, ns, 4): stop offsets (2) and airborne loads (2)
    Hy: NDArray[np.float64]  # (64, ns, 2): road heights at the start of the step
    Hs: NDArray[np.float64]  # (64, ns, 2): road slopes over the step
    Kc: NDArray[np.float64]  # (2, ns): command -Kc s
    V: NDArray[np.float64]  # (2, ns): seat accelerations
    Wphi: NDArray[np.float64]
    Wa: NDArray[np.float64]
    Wb: NDArray[np.float64]
    Wc: NDArray[np.float64]
    Wd: float
    lag: bool
    Acont: NDArray[np.float64]  # (64, ns, ns): the continuous matrix of each pattern
    Bcont: NDArray[np.float64]  # (64, ns, 10): its inputs [command, offsets, road, slope]


def _system(plant: Plant, K: NDArray[np.float64], hw: Hardware, sw: Nonlinearities,
            dt: float) -> _System:
    car = plant.car
    n = car.A.shape[0]
    lag = sw.lag and hw.bandwidth is not None
    ns = n + 2 if lag else n
    A0 = np.zeros((ns, ns))
    A0[:n, :n] = car.A
    Kc = np.zeros((2, ns))
    Kc[:, :n] = K
    Bcmd = np.zeros((ns, 2))
    if lag:
        assert hw.bandwidth is not None
        wb = 2 * math.pi * hw.bandwidth
        A0[:n, n:] = car.B
        A0[n:, n:] = -wb * np.eye(2)
        Bcmd[n:] = wb * np.eye(2)
    else:
        Bcmd[:n] = car.B
    Bc = np.zeros((ns, 4))
    Bc[:n, :2] = car.B  # stop forces act along the suspension, like the actuators
    Bc[car.index("xt1_dot"), 2] = 1.0 / car.params.m_t1
    Bc[car.index("xt2_dot"), 3] = 1.0 / car.params.m_t2
    G0 = np.zeros((ns, 2))
    G1 = np.zeros((ns, 2))
    G0[:n], G1[:n] = car.G[:, :2], car.G[:, 2:]
    p = car.params
    kt, ct = (p.k_t1, p.k_t2), (p.c_t1, p.c_t2)
    axle = (car.index("xt1"), car.index("xt2"))
    axle_rate = (car.index("xt1_dot"), car.index("xt2_dot"))
    travel_rows = np.zeros((2, ns))
    travel_rows[0, [0, 1, axle[0]]] = [1.0, p.b1, -1.0]
    travel_rows[1, [0, 1, axle[1]]] = [1.0, -p.b2, -1.0]
    stops_on = sw.stops and hw.travel is not None
    npat = 64
    Phi, Hu = np.zeros((npat, ns, ns)), np.zeros((npat, ns, 2))
    Acont, Bcont = np.zeros((npat, ns, ns)), np.zeros((npat, ns, 10))
    Hc, Hy, Hs = (np.zeros((npat, ns, 4)), np.zeros((npat, ns, 2)), np.zeros((npat, ns, 2)))
    for pat in range(npat):
        sat, lift, stop = pat & 3, (pat >> 2) & 3, (pat >> 4) & 3
        if (lift and not sw.lift_off) or (stop and not stops_on):
            continue  # a pattern the switches make unreachable (the held commands' patterns
            # are kept without saturation too: a sampled controller holds its command)
        live = [i for i in range(2) if not (sat >> i) & 1]  # actuators following -K x
        Ap = A0 - Bcmd[:, live] @ Kc[live]
        g0p, g1p = G0.copy(), G1.copy()
        for j in range(2):
            if (lift >> j) & 1:  # airborne: the tyre's linear force is cancelled
                Ap[:, axle[j]] += Bc[:, 2 + j] * kt[j]
                Ap[:, axle_rate[j]] += Bc[:, 2 + j] * ct[j]
                g0p[:, j] -= Bc[:, 2 + j] * kt[j]
                g1p[:, j] -= Bc[:, 2 + j] * ct[j]
            if (stop >> j) & 1:  # in the stop: its stiffness along the suspension
                Ap -= np.outer(Bc[:, j], hw.stop_stiffness[j] * travel_rows[j])
        Bin = np.hstack([Bcmd, Bc, g0p, g1p])
        Acont[pat], Bcont[pat] = Ap, Bin
        Phi[pat], g0, g1 = _discretise(Ap, Bin, dt)
        Hu[pat], Hc[pat] = g0[:, :2], g0[:, 2:6]
        Hy[pat] = g0[:, 6:8]
        Hs[pat] = g0[:, 8:10] + g1[:, 6:8]
    V = np.zeros((2, ns))
    V[:, :n] = car.passenger_acceleration_rows
    wk = wk_filter()
    Wphi, wa, wb1 = _discretise(wk.A, wk.B[:, None], dt)
    # FOH: w[k+1] = Phi w[k] + Gamma0 B a[k] + Gamma1 B (a[k+1] - a[k]) / dt
    Wa = wa[:, 0] - wb1[:, 0] / dt
    Wb = wb1[:, 0] / dt
    if not np.all(np.isfinite(Phi)):
        raise EvaluationError("the discretised loop is not finite")
    return _System(Phi, Hu, Hc, Hy, Hs, Kc, V, Wphi, Wa, Wb, np.asarray(wk.C, float),
                   float(wk.D), lag, Acont, Bcont)


@lru_cache(maxsize=8)
def _cached_system(plant: Plant, k_bytes: bytes, k_shape: tuple[int, ...], hw: Hardware,
                   sw: Nonlinearities, dt: float) -> _System:
    """:func:`_system`, kept for the last few gains: a verification simulates one gain on
    several roads and events, and the 64 discretisations are its fixed cost."""
    K = np.frombuffer(k_bytes, dtype=float).reshape(k_shape)
    return _system(plant, K, hw, sw, dt)


_NO_CONTROLLER = (np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((2, 0)), np.zeros((2, 0)),
                  np.zeros((0, 2)), np.full(2, np.inf), np.zeros((0, 1)), np.zeros((0, 6)),
                  np.zeros((1, 0)), 0, np.zeros((0, 0)))
"""The sampled controller's arguments of the step loop for a continuous feedback."""


def simulate_nonlinear(
    plant: Plant, K: NDArray[np.float64], road: RoadProfile, *,
    switches: Nonlinearities | None = None, hardware: Hardware | None = None,
    settle: float = 0.0, record_every: int = 1, x0: NDArray[np.float64] | None = None,
) -> NonlinearResult:
    """Simulate ``u = -K x`` with the car's nonlinearities on a road profile.

    Parameters
    ----------
    plant : Plant
        Prepared scenario (vehicle; ``[actuator]``, ``[stops]`` and ``[limits]`` through
        ``hardware`` unless given).
    K : ndarray (2, 12)
        State-feedback gain [N per unit of state].
    road : RoadProfile
        Road heights at both wheels; its step ``road.dt`` [s] is the recursion's.
    switches : Nonlinearities, optional
        Which nonlinearities are on (all, by default).
    hardware : Hardware, optional
        The nonlinearities' numbers (:func:`hardware_of` the plant by default).
    settle : float
        Initial time [s] left out of the fractions (the start-up transient).
    record_every : int
        Record every this many steps (the fractions count every step).
    x0 : ndarray (12,) or (14,), optional
        Initial state (zero, the static equilibrium, by default; with a lag, the two force
        states follow the plant's twelve).

    Raises
    ------
    EvaluationError
        The linear closed loop is unstable.
    ParameterError
        A bad ``record_every``, ``settle`` or ``x0``.
    """
    sw = switches if switches is not None else Nonlinearities()
    hw = hardware if hardware is not None else hardware_of(plant)
    check_run_options(record_every, settle)
    K = np.asarray(K, dtype=float)
    car = plant.car
    if np.max(np.linalg.eigvals(car.A - car.B @ K).real) >= 0:
        raise EvaluationError("the closed loop is unstable; it cannot be simulated")
    dt = float(road.dt)
    sysm = _cached_system(plant, K.tobytes(), K.shape, hw, sw, dt)
    ns = sysm.Phi.shape[1]
    s0 = np.zeros(ns)
    if x0 is not None:
        x0 = np.asarray(x0, dtype=float)
        if x0.shape not in ((12,), (ns,)):
            raise ParameterError(f"x0 must have 12 or {ns} entries, got shape {x0.shape}")
        s0[: x0.size] = x0
        if sysm.lag and x0.size == 12:
            s0[12:] = -K @ x0
    return run_loop(plant, sysm, hw, sw, road, s0, settle=settle, record_every=record_every)


def check_run_options(record_every: Any, settle: Any) -> None:
    """Refuse a bad ``record_every`` (a whole number >= 1) or ``settle`` (a time >= 0 [s]).

    Raises
    ------
    ParameterError
        The message names the option.
    """
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ParameterError(f"record_every must be a whole number >= 1, got {record_every!r}")
    if not (settle >= 0 and math.isfinite(settle)):
        raise ParameterError(f"settle must be a non-negative time in s, got {settle!r}")


def run_loop(plant: Plant, sysm: _System, hw: Hardware, sw: Nonlinearities,
             road: RoadProfile, s0: NDArray[np.float64], *, settle: float,
             record_every: int, sampled: tuple[Any, ...] | None = None) -> NonlinearResult:
    """Run the compiled step loop of ``sysm`` on ``road`` from ``s0`` and collect its result.

    ``sampled``: the sampled controller's arguments of the loop (``m_steps, cA, cB, cC, cD,
    cG, cmax, Ps, Qa, noise, delay, ysave``), None for the continuous feedback of ``sysm``."""
    dt = float(road.dt)
    T = road.y1.size
    nrec = (T - 1) // record_every + 1
    out = np.full((len(NONLINEAR_OUTPUTS), nrec), np.nan)
    counts = np.zeros(8, dtype=np.int64)
    p = plant.car.params
    stops_on = sw.stops and hw.travel is not None
    lim = np.asarray(hw.travel if hw.travel is not None else (np.inf, np.inf), dtype=float)
    k_settle = math.ceil(settle / dt - 1e-9)
    m_steps, *ctrl = sampled if sampled is not None else (0, *_NO_CONTROLLER)
    done = step_loop()(
        sysm.Phi, sysm.Hu, sysm.Hc, sysm.Hy, sysm.Hs, sysm.Kc, sysm.V, sysm.Wphi, sysm.Wa,
        sysm.Wb, sysm.Wc, sysm.Wd, np.ascontiguousarray(road.y1, dtype=float),
        np.ascontiguousarray(road.y2, dtype=float), dt, s0, sysm.lag, sw.saturation,
        np.asarray(hw.max_force, dtype=float), sw.lift_off,
        np.asarray(hw.static_load, dtype=float), np.array([p.k_t1, p.k_t2]),
        np.array([p.c_t1, p.c_t2]), stops_on, lim, np.asarray(hw.stop_stiffness, float),
        p.b1, p.b2, k_settle, record_every, out, counts, m_steps, sysm.Acont, sysm.Bcont,
        *ctrl)
    steps = max(1, T - k_settle)
    frac = counts[:6] / steps
    return NonlinearResult(
        t=np.arange(nrec, dtype=np.float64) * (dt * record_every),
        outputs={name: out[i] for i, name in enumerate(NONLINEAR_OUTPUTS)},
        dt=dt, record_every=record_every, settle=settle, hardware=hw, switches=sw,
        saturated_fraction=(float(frac[0]), float(frac[1])),
        lift_off_fraction=(float(frac[2]), float(frac[3])),
        stop_fraction=(float(frac[4]), float(frac[5])),
        stop_hits=(int(counts[6]), int(counts[7])),
        diverged=bool(done < T),
        sensor_samples=(ctrl[-1] if sampled is not None and ctrl[-1].shape[0] else None),
    )
