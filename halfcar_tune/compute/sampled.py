"""The half-car as a sampled-data plant: zero-order hold, exact noise, actuator lag, sensors.

A controller that runs at ``fs = 1 / T`` reads its sensors at the instants ``t_k = k T`` and
holds its command constant over ``[t_k, t_k+1)``. The continuous truth is the augmented
model of :mod:`halfcar_tune.compute.augmented` (plant, road shaping filter, Pade delay of the
rear wheel, Wk filters) with, when the actuator has a finite bandwidth ``bw`` [Hz], a
first-order lag per actuator, ``f' = 2 pi bw (u_cmd - f)`` (the force ``f`` becomes a state
and the command ``u_cmd`` the input); without one the force is the held command.

Between two instants the state ``z`` obeys ``z' = F z + G u + E xi`` with ``u`` constant and
``xi`` white of intensity ``W``, so exactly (:func:`zoh`, :func:`van_loan_noise`)::

    z[k+1] = Phi z[k] + Gam u[k] + w[k],   Phi = e^{F T},  Gam = int_0^T e^{F s} ds G,
    E[w w'] = Qw = int_0^T e^{F s} E W E' e^{F' s} ds            (Van Loan, 1978).

A sensor sampled at ``t_k`` (just before the new command acts) reads ``y = Cy z + Dy h +
v``: ``h`` is the force acting then (the previous command held, for an ideal actuator: an
accelerometer sees it directly), ``v`` white with the variance ``d^2 fs / 2`` of a one-sided
density ``d`` band-limited by an ideal anti-alias filter at Nyquist. An axle accelerometer
also sees the tyre damping's share of the road's white rate (``E`` row): that part is
counted as extra white measurement noise of variance ``e^2 W fs`` (its correlation with the
process noise is neglected; it is 14.6 N s/m over 87 kg, small beside a MEMS sensor's noise).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from halfcar_tune.compute.augmented import VARIABLES
from halfcar_tune.compute.evaluate import Plant
from halfcar_tune.errors import ParameterError
from halfcar_tune.model.sensors import SENSORS, SensorSet, sensor_coefficients
from halfcar_tune.model.vehicle import COORDINATES

__all__ = ["Measurements", "SampledPlant", "cost_quadrature", "measurements", "sample_plant",
           "sampled_cost", "van_loan_noise", "zoh"]

Array = NDArray[np.float64]


def zoh(F: Array, G: Array, T: float) -> tuple[Array, Array]:
    """``Phi = e^{F T}`` and ``Gam = int_0^T e^{F s} ds G``: the exact discrete model of
    ``z' = F z + G u`` with ``u`` held over the sample [s]."""
    n, m = G.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = F, G
    E = sla.expm(M * T)
    return E[:n, :n], E[:n, n:]


def van_loan_noise(F: Array, E: Array, W: float, T: float) -> tuple[Array, Array]:
    """``Phi = e^{F T}`` and the covariance of the noise a sample integrates,
    ``Qw = int_0^T e^{F s} E W E' e^{F' s} ds`` (Van Loan's method: the upper-right block of
    ``expm([[-F, E W E'], [0, F']] T)`` times ``Phi``).

    Parameters
    ----------
    F : ndarray (n, n)
        Continuous state matrix [1/s].
    E : ndarray (n,) or (n, p)
        White-noise input.
    W : float
        Noise intensity (``E[xi(t) xi(s)] = W delta(t - s)``).
    T : float
        Sample time [s].
    """
    n = F.shape[0]
    Ec = np.asarray(E, dtype=float).reshape(n, -1)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = W * Ec @ Ec.T
    M[n:, n:] = F.T
    X = sla.expm(M * T)
    Phi = X[n:, n:].T
    Qw = Phi @ X[:n, n:]
    return Phi, 0.5 * (Qw + Qw.T)


def sampled_cost(F: Array, G: Array, Mc: Array, T: float) -> Array:
    """``Md = int_0^T Phit(s)' Mc Phit(s) ds`` with ``Phit = expm([[F, G], [0, 0]] s)``: the
    cost ``int [z; u]' Mc [z; u] dt`` of one sample with ``u`` held, as a quadratic form in
    ``[z_k; u_k]`` (Van Loan: the lower-right block of ``expm([[-Ft', Mc], [0, Ft]] T)``, its
    transpose, times its upper-right block)."""
    n, m = G.shape
    N = n + m
    Ft = np.zeros((N, N))
    Ft[:n, :n], Ft[:n, n:] = F, G
    M = np.zeros((2 * N, 2 * N))
    M[:N, :N] = -Ft.T
    M[:N, N:] = Mc
    M[N:, N:] = Ft
    X = sla.expm(M * T)
    Md = X[N:, N:].T @ X[:N, N:]
    return 0.5 * (Md + Md.T)


def cost_quadrature(F: Array, G: Array, T: float, nodes: int = 16
                    ) -> tuple[Array, Array]:
    """Nodes and weights that make :func:`sampled_cost` a cheap linear map:
    ``Md = sum_j w_j Phit_j' Mc Phit_j`` with ``Phit_j = expm([[F, G], [0, 0]] s_j)`` at the
    ``nodes`` Gauss-Legendre points ``s_j`` of ``[0, T]`` (composite: one rule per piece of
    at most ``1 / rho(F)``, so that the error is below 1e-13 relative).

    Returns
    -------
    Phit : ndarray (J, n+m, n+m)
    w : ndarray (J,)
    """
    n, m = G.shape
    N = n + m
    Ft = np.zeros((N, N))
    Ft[:n, :n], Ft[:n, n:] = F, G
    rho = float(np.abs(np.linalg.eigvals(F)).max())
    pieces = max(1, math.ceil(rho * T))
    x, wx = np.polynomial.legendre.leggauss(nodes)
    h = T / pieces
    s = np.concatenate([(i + 0.5) * h + 0.5 * h * x for i in range(pieces)])
    w = np.tile(0.5 * h * wx, pieces)
    return np.stack([sla.expm(Ft * sj) for sj in s]), w


@dataclass(frozen=True)
class Measurements:
    """Sensor rows over the continuous design state ``[plant (12), road (1), Pade delay]``.

    ``y = C s + D f + e xi + v``: ``f`` the force acting on the plant, ``xi`` the road's white
    noise, ``v`` the sensor noise of one-sided density ``densities``.
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    C: Array
    """(ny, 12 + 1 + Pade order)."""
    D: Array
    """(ny, 2) over the actuator forces [unit per N]."""
    e: Array
    """(ny,) white road-rate feedthrough (axle accelerations)."""
    densities: Array
    """(ny,) one-sided noise densities [unit / sqrt(Hz)]."""


def measurements(plant: Plant, sensors: SensorSet | Sequence[tuple[str, float]]
                 ) -> Measurements:
    """The rows of the catalogue's sensors (:mod:`halfcar_tune.model.sensors`) on ``plant``.

    A displacement sensor reads ``c . q``, a rate sensor ``c . q'``, an accelerometer
    ``c . q''`` with ``q''`` the velocity rows of the augmented model (plant, road and delay
    columns, the actuator input and the road's white noise).
    """
    noise = sensors.noise if isinstance(sensors, SensorSet) else tuple(sensors)
    aug = plant.aug
    n6 = len(COORDINATES)
    ns = aug.blocks["delay"].stop
    rows, D, e, units = [], [], [], []
    for name, _ in noise:
        if name not in SENSORS:
            raise ParameterError(f"unknown sensor {name!r} (known: {', '.join(SENSORS)})")
        c = np.array(sensor_coefficients(name, plant.scenario.vehicle))
        q = SENSORS[name].quantity
        row = np.zeros(ns)
        if q == "displacement":
            row[:n6] = c
            D.append(np.zeros(2))
            e.append(0.0)
        elif q == "velocity":
            row[n6:2 * n6] = c
            D.append(np.zeros(2))
            e.append(0.0)
        else:
            row = c @ aug.A[n6:2 * n6, :ns]
            D.append(c @ aug.B[n6:2 * n6])
            e.append(float(c @ aug.E[n6:2 * n6]))
        rows.append(row)
        units.append(SENSORS[name].unit)
    return Measurements(tuple(n for n, _ in noise), tuple(units), np.array(rows),
                        np.array(D), np.array(e), np.array([float(d) for _, d in noise]))


@dataclass(frozen=True, eq=False)
class SampledPlant:
    """The discrete truth and design models of one plant, rate, actuator and sensor set.

    State ``z = [plant (12), road (1), Pade delay, Wk filters (16, when kept), actuator
    forces (2, with a lag)]``; the design state ``s`` is ``z`` without the Wk filters, the
    regulated state ``x`` the plant and the actuator forces.
    """

    plant: Plant
    sample_time: float
    """``T`` [s]."""
    delay_samples: int
    actuator_bandwidth: float | None
    """[Hz], None for an ideal actuator."""
    meas: Measurements
    states: tuple[str, ...]
    """Names of ``z``."""
    Phi: Array
    Gam: Array
    Qw: Array
    i_s: NDArray[np.intp]
    """Indices of the design state in ``z``."""
    i_x: NDArray[np.intp]
    """Indices of the regulated state in ``z`` (plant, then actuator forces)."""
    Cy: Array
    """Sensor rows over ``z``."""
    Dy: Array
    """Sensor rows over the force acting at the sample, the previous command held (zero
    with an actuator lag, whose force is a state)."""
    Rv: Array
    """(ny,) sample variances of the sensor noise [unit^2]."""
    out: Array
    """Rows of :data:`~halfcar_tune.compute.augmented.VARIABLES` over ``z`` (force rows:
    the lag states, or zero when the force is the held command)."""
    force_is_command: bool
    """No actuator lag: the force over a sample is the command applied then."""
    Fx: Array
    """Continuous regulated model ``x' = Fx x + Gx u`` (plant and lag)."""
    Gx: Array
    cost_Phit: Array
    """Quadrature of :func:`cost_quadrature` for the regulated model."""
    cost_w: Array
    wk: bool
    """Whether the Wk filters are kept (their responses are NaN otherwise)."""


def _continuous_truth(plant: Plant, bw: float | None, wk: bool
                      ) -> tuple[Array, Array, Array, Array, list[str], NDArray[np.intp],
                                 NDArray[np.intp]]:
    aug = plant.aug
    keep = np.arange(aug.A.shape[0] if wk else aug.blocks["delay"].stop)
    F = aug.A[np.ix_(keep, keep)]
    G = aug.B[keep]
    E = aug.E[keep]
    C = aug.C[:, keep]
    n0 = keep.size
    names = [f"z{i}" for i in range(n0)]
    from halfcar_tune.model.vehicle import STATES

    names[:12] = list(STATES)
    names[12] = "road"
    ns = aug.blocks["delay"].stop
    names[13:ns] = [f"pade{i}" for i in range(ns - 13)]
    if wk:
        nw = (n0 - ns) // 2
        names[ns:] = [f"wk1_{i}" for i in range(nw)] + [f"wk2_{i}" for i in range(nw)]
    i_x = np.arange(12)
    i_s = np.arange(ns)
    if bw is not None:
        w = 2 * math.pi * bw
        Fl = np.zeros((n0 + 2, n0 + 2))
        Fl[:n0, :n0] = F
        Fl[:n0, n0:] = G  # the force state drives the plant
        Fl[n0:, n0:] = -w * np.eye(2)
        G = np.vstack([np.zeros((n0, 2)), w * np.eye(2)])
        E = np.concatenate([E, np.zeros(2)])
        C = np.hstack([C, np.zeros((C.shape[0], 2))])
        F = Fl
        names += ["f1", "f2"]
        i_x = np.r_[i_x, n0, n0 + 1]
        i_s = np.r_[i_s, n0, n0 + 1]
    return F, G, E, C, names, i_s, i_x


def sample_plant(plant: Plant, sensors: SensorSet | Measurements, *,
                 sample_rate: float | None = None, delay_samples: int | None = None,
                 actuator_bandwidth: float | None = None, wk: bool = True) -> SampledPlant:
    """The sampled models of ``plant`` (cached per plant object and arguments).

    Parameters
    ----------
    plant : Plant
        The prepared scenario.
    sensors : SensorSet or Measurements
        The sensor set (its rate and delay are used unless given), or sensor rows of one's
        own (then ``sample_rate`` and ``delay_samples`` are required).
    sample_rate : float, optional
        ``fs`` [Hz].
    delay_samples : int, optional
        Whole samples between a measurement and the command computed from it acting.
    actuator_bandwidth : float or None
        First-order actuator lag's bandwidth [Hz]; None for an ideal force source.
    wk : bool
        Keep the Wk filters (the responses ``xp1_acc_wk``, ``xp2_acc_wk``; 16 more states).
    """
    if isinstance(sensors, SensorSet):
        meas = measurements(plant, sensors)
        fs = float(sensors.sample_rate if sample_rate is None else sample_rate)
        d = sensors.delay_samples if delay_samples is None else delay_samples
    else:
        if sample_rate is None or delay_samples is None:
            raise ParameterError("sample_rate and delay_samples are needed with Measurements")
        meas, fs, d = sensors, float(sample_rate), delay_samples
    if not (fs > 0 and math.isfinite(fs)):
        raise ParameterError(f"sample_rate must be positive, got {fs!r} Hz")
    if isinstance(d, bool) or not isinstance(d, int) or d < 0:
        raise ParameterError(f"delay_samples must be a whole number >= 0, got {d!r}")
    if actuator_bandwidth is not None and not (0 < actuator_bandwidth < math.inf):
        raise ParameterError(f"actuator bandwidth must be positive, got {actuator_bandwidth!r}"
                             " Hz")
    return _sample_plant(plant, meas, fs, d, actuator_bandwidth, wk)


def _meas_key(m: Measurements) -> tuple[object, ...]:
    return (m.names, m.C.tobytes(), m.D.tobytes(), m.e.tobytes(), m.densities.tobytes())


_CACHE: dict[tuple[object, ...], SampledPlant] = {}


def _sample_plant(plant: Plant, meas: Measurements, fs: float, d: int, bw: float | None,
                  wk: bool) -> SampledPlant:
    key = (id(plant), _meas_key(meas), fs, d, bw, wk)
    hit = _CACHE.get(key)
    if hit is not None and hit.plant is plant:
        return hit
    T = 1.0 / fs
    F, G, E, C, names, i_s, i_x = _continuous_truth(plant, bw, wk)
    Phi, Qw = van_loan_noise(F, E, plant.aug.W, T)
    _, Gam = zoh(F, G, T)
    nz = F.shape[0]
    ns0 = meas.C.shape[1]
    Cy = np.zeros((len(meas.names), nz))
    Cy[:, :ns0] = meas.C
    if bw is None:
        Dy = meas.D.copy()
    else:
        Cy[:, nz - 2:] = meas.D
        Dy = np.zeros_like(meas.D)
    Rv = meas.densities**2 * fs / 2.0 + meas.e**2 * plant.aug.W * fs
    out = C.copy()
    f1, f2 = plant.aug.force_rows
    if bw is not None:
        out[f1, nz - 2] = 1.0
        out[f2, nz - 1] = 1.0
    if not wk:
        out[[VARIABLES.index("xp1_acc_wk"), VARIABLES.index("xp2_acc_wk")]] = np.nan
    Fx, Gx = F[np.ix_(i_x, i_x)], G[i_x]
    Phit, w = cost_quadrature(Fx, Gx, T)
    sp = SampledPlant(plant=plant, sample_time=T, delay_samples=d, actuator_bandwidth=bw,
                      meas=meas, states=tuple(names), Phi=Phi, Gam=Gam, Qw=Qw, i_s=i_s,
                      i_x=i_x, Cy=Cy, Dy=Dy, Rv=Rv, out=out, force_is_command=bw is None,
                      Fx=Fx, Gx=Gx, cost_Phit=Phit, cost_w=w, wk=wk)
    if len(_CACHE) > 32:
        _CACHE.clear()
    _CACHE[key] = sp
    return sp
